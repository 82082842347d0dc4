#include "taptr/runtime/cpu_kernels.h"

#include <dlfcn.h>

#include <cstdlib>

namespace taptr {

namespace {

bool cpu_has_avx512() {
#if defined(__x86_64__) && defined(__GNUC__)
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
         __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl");
#else
  return false;
#endif
}

}  // namespace

void prefer_avx512_kernels() {
  if (std::getenv("ATEN_CPU_CAPABILITY") == nullptr && cpu_has_avx512())
    setenv("ATEN_CPU_CAPABILITY", "avx512", 0);
}

std::string cpu_kernels_requested() {
  const char* v = std::getenv("ATEN_CPU_CAPABILITY");
  return v ? std::string(v) : std::string("default (LibTorch's choice)");
}

std::string blas_kernels() {
  using CoreName = char* (*)();
  if (auto core = reinterpret_cast<CoreName>(dlsym(RTLD_DEFAULT, "openblas_get_corename")))
    return std::string("OpenBLAS ") + core();
  return "not OpenBLAS";
}

}  // namespace taptr
