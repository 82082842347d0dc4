project('gst-taptr', 'cpp', 'c',
  version : '0.1.0',
  license : 'LGPL-2.1-or-later',
  meson_version : '>= 1.0.0',
  default_options : ['cpp_std=c++17', 'buildtype=release', 'warning_level=2', 'b_ndebug=if-release'])

cxx = meson.get_compiler('cpp')

# LibTorch has no pkg-config file: read its flags from its CMake config
# (Debian's, or the one under the directory given with -Dlibtorch=DIR).
libtorch_probe = run_command(files('build-aux/libtorch-flags.sh'), get_option('libtorch'), check : false)
if libtorch_probe.returncode() != 0
  error('LibTorch not found: ' + libtorch_probe.stderr().strip() +
        '\nInstall libtorch-dev, or pass -Dlibtorch=DIR (e.g. .../site-packages/torch).')
endif
torch_cxxflags = []
torch_includes = []
torch_libdir = ''
foreach line : libtorch_probe.stdout().strip().split('\n')
  # Values may contain '=' (e.g. -D_GLIBCXX_USE_CXX11_ABI=0): cut at the first one only.
  if line.startswith('CXXFLAGS=')
    foreach flag : line.substring(9).split(' ')
      if flag != ''
        torch_cxxflags += flag
      endif
    endforeach
  elif line.startswith('INCLUDES=')
    foreach inc : line.substring(9).split(';')
      if inc != '' and inc != '/usr/include'
        torch_includes += '-isystem' + inc
      endif
    endforeach
  elif line.startswith('LIBDIR=')
    torch_libdir = line.substring(7)
  endif
endforeach
if torch_libdir == ''
  error('LibTorch CMake config gave no library directory')
endif
torch_link = ['-L' + torch_libdir, '-Wl,-rpath,' + torch_libdir, '-Wl,--no-as-needed']
foreach lib : ['torch', 'torch_cpu', 'c10', 'torch_cuda', 'c10_cuda']
  if cxx.find_library(lib, dirs : [torch_libdir], required : lib in ['torch', 'torch_cpu', 'c10']).found()
    torch_link += '-l' + lib
  endif
endforeach
torch_link += '-Wl,--as-needed'
torch_dep = declare_dependency(compile_args : torch_cxxflags + torch_includes, link_args : torch_link,
  dependencies : dependency('threads'))

# at::parallel_for is a header template: code compiled without OpenMP runs
# its loop on the calling thread alone, so libtaptr's CPU kernels need
# -fopenmp to use the thread count LibTorch is given. They must share
# LibTorch's OpenMP runtime, so link the one in LibTorch's library directory
# (Debian's libgomp.so.1 in the system directory; Python wheels bundle
# libgomp-<hash>.so.1, other builds Intel's libiomp5, which has GNU entry
# points too), and else the compiler's own.
bundled_gomp = run_command('sh', '-c', 'ls "$1"/libgomp*.so* "$1"/libiomp5*.so 2>/dev/null | head -n 1', 'sh',
  torch_libdir, check : false).stdout().strip()
if bundled_gomp != ''
  openmp_dep = declare_dependency(compile_args : '-fopenmp', link_args : bundled_gomp)
else
  openmp_dep = dependency('openmp', required : false)
  if not openmp_dep.found()
    warning('No OpenMP: the CPU kernels of libtaptr will run on one thread')
  endif
endif

add_project_arguments('-Wno-unused-parameter', '-Wno-sign-compare', language : 'cpp')

# Where the installed plugin and tools find libtaptr and libgsttaptrmeta: under /usr, the
# linker's own directories; elsewhere (/usr/local, /opt/...) an rpath to PREFIX/LIBDIR, so that
# such an install needs only GST_PLUGIN_PATH (docs/install.md).
taptr_install_rpath = get_option('prefix') == '/usr' ? '' : get_option('prefix') / get_option('libdir')

# The shipped default model (models/, docs/training.md).
default_model_name = 'taptr-default.safetensors'

subdir('lib')
subdir('tools')
if not get_option('lib_only')
  subdir('gst-taptr')
  subdir('examples')
endif
if get_option('tests')
  subdir('tests')
endif
if get_option('fuzzing')
  subdir('fuzz')
endif
if get_option('tests') and not get_option('lib_only')
  subdir('tests/gst')
endif
install_subdir('models', install_dir : get_option('datadir') / 'gst-taptr', exclude_files : ['README.md'])
