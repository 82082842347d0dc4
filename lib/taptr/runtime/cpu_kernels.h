// Which of LibTorch's CPU kernel sets (ATen's "CPU capability") runs.
#pragma once

#include <string>

namespace taptr {

// LibTorch 1.13 ships AVX2 and AVX-512 builds of its vectorised CPU kernels
// (softmax, layer norm, element-wise ops) but runs the AVX-512 ones only when
// the environment variable ATEN_CPU_CAPABILITY=avx512 asks for them, because
// some CPUs lower their clock under AVX-512. On a CPU with AVX-512 F, BW, DQ
// and VL, and with ATEN_CPU_CAPABILITY unset, this sets it to avx512: the
// default model's streaming benchmark ran 4-5 % faster with it on an AMD EPYC
// (Zen 4) machine (docs/performance.md). Set ATEN_CPU_CAPABILITY=avx2 (or
// default) to keep LibTorch's own choice.
//
// LibTorch reads the variable once, when its first CPU kernel runs, so this
// must be called before any tensor work in the process; later calls change
// nothing. Process-wide.
void prefer_avx512_kernels();

// The kernel set asked for: the value of ATEN_CPU_CAPABILITY, or "default
// (LibTorch's choice)" when unset.
std::string cpu_kernels_requested();

// The kernel set of the BLAS that LibTorch's matrix products call: "OpenBLAS
// <core>" (openblas_get_corename), or "not OpenBLAS". OpenBLAS picks its core
// when it loads, from the CPU or from the environment variable
// OPENBLAS_CORETYPE; Debian's OpenBLAS 0.3.21 does not know AMD Zen 4 and
// picks its Haswell (AVX2) kernels there, where OPENBLAS_CORETYPE=SKYLAKEX
// selects its AVX-512 ones (docs/performance.md). It must be set in the
// environment the process starts with.
std::string blas_kernels();

}  // namespace taptr
