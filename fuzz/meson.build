# libFuzzer harnesses of the parsers that read user files (docs/hardening.md,
# "Fuzzing"). Only with -Dfuzzing=true, in a build directory of its own
# configured with clang:
#   CC=clang CXX=clang++ meson setup build-fuzz -Dfuzzing=true
#   ninja -C build-fuzz fuzzers        (or name fuzz/fuzz_safetensors ...)
#   fuzz/run-fuzzers.sh [SECONDS]
# Each harness compiles the parser sources it covers itself, instrumented
# (coverage, AddressSanitizer, UndefinedBehaviorSanitizer), rather than
# linking the libtaptr of the build; LibTorch is linked as libtaptr links it.
if cxx.get_id() != 'clang'
  error('-Dfuzzing=true needs clang and its libFuzzer (Debian: clang, libclang-rt-dev); this build directory uses ' +
        cxx.get_id() + '. Configure a separate one: CC=clang CXX=clang++ meson setup build-fuzz -Dfuzzing=true')
endif
fuzz_flags = ['-fsanitize=fuzzer,address,undefined', '-fno-sanitize-recover=undefined']
if not cxx.links('''#include <cstddef>
                   #include <cstdint>
                   extern "C" int LLVMFuzzerTestOneInput(const uint8_t*, size_t) { return 0; }''',
                 args : fuzz_flags, name : 'libFuzzer with AddressSanitizer and UBSan')
  error('clang cannot link with ' + ' '.join(fuzz_flags) + ' (Debian: install libclang-rt-dev, which has libFuzzer)')
endif
fuzz_cpp_args = fuzz_flags + ['-fno-omit-frame-pointer', '-g']

fuzz_json = files('../lib/taptr/io/json.cpp')
# write_safetensors writes through atomic_file.
fuzz_safetensors_src = files('../lib/taptr/io/safetensors.cpp', '../lib/taptr/io/atomic_file.cpp') + fuzz_json

fuzzers = []
fuzzers += executable('fuzz_safetensors', 'fuzz_safetensors.cpp', fuzz_safetensors_src,
  include_directories : libtaptr_inc, cpp_args : fuzz_cpp_args, link_args : fuzz_flags,
  dependencies : torch_dep)
fuzzers += executable('fuzz_model_config', 'fuzz_model_config.cpp', '../lib/taptr/io/config.cpp', fuzz_json,
  include_directories : libtaptr_inc, cpp_args : fuzz_cpp_args, link_args : fuzz_flags)
fuzzers += executable('fuzz_tap_clip', 'fuzz_tap_clip.cpp', '../lib/taptr/io/tap_clip.cpp', fuzz_safetensors_src,
  include_directories : libtaptr_inc, cpp_args : fuzz_cpp_args, link_args : fuzz_flags,
  dependencies : torch_dep)
fuzz_glib_dep = dependency('glib-2.0', required : false)
if fuzz_glib_dep.found()
  fuzzers += executable('fuzz_query_file', 'fuzz_query_file.cpp', '../gst-taptr/point_selection.cpp',
    cpp_args : fuzz_cpp_args, link_args : fuzz_flags, dependencies : fuzz_glib_dep)
else
  warning('No glib-2.0: fuzz_query_file (the query-file parser of the element) is not built')
endif
alias_target('fuzzers', fuzzers)
