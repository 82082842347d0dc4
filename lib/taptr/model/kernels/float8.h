// Eight-float vectors for the CPU inference kernels (GCC/Clang vector
// extensions): one AVX register in a TAPTR_CPU_CLONES x86-64-v3 clone, two
// SSE registers in the baseline code. Only for use inside inlined kernel
// code, so their ABI does not matter.
#pragma once

#include <cstdint>
#include <cstring>

#include "taptr/model/kernels/cpu_clones.h"

// GCC warns that passing these vectors by value in baseline code has another
// ABI than with AVX; they never cross a non-inlined call, so for the rest of
// the including kernel file the warning is noise.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wpsabi"
#endif

namespace taptr {

typedef float Float8 __attribute__((vector_size(32)));
typedef int32_t Int8 __attribute__((vector_size(32)));  // eight int32 lanes

TAPTR_ALWAYS_INLINE inline Float8 load8(const float* p) {
  Float8 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

TAPTR_ALWAYS_INLINE inline void store8(float* p, Float8 v) { std::memcpy(p, &v, sizeof v); }

// (0 + x: a scalar add, then one broadcast; other spellings were measured
// to build the vector lane by lane through the stack.)
TAPTR_ALWAYS_INLINE inline Float8 broadcast8(float x) { return Float8{} + x; }

TAPTR_ALWAYS_INLINE inline float sum8(Float8 v) {
  return ((v[0] + v[4]) + (v[1] + v[5])) + ((v[2] + v[6]) + (v[3] + v[7]));
}

TAPTR_ALWAYS_INLINE inline Float8 max8(Float8 a, Float8 b) { return a > b ? a : b; }

TAPTR_ALWAYS_INLINE inline float max_lane8(Float8 v) {
  float m = v[0];
  for (int k = 1; k < 8; ++k) m = v[k] > m ? v[k] : m;
  return m;
}

// exp(x) for x <= 0 (softmax after subtracting the maximum), to about one
// ulp: 2^n * p(r) with x = n ln 2 + r, |r| <= ln2 / 2, and the polynomial
// of the Cephes expf. Gives exactly 0 below -87.3 (and for -inf), NaN for
// NaN.
TAPTR_ALWAYS_INLINE inline Float8 exp_nonpositive8(Float8 x) {
  const Float8 shifter = broadcast8(12582912.f);  // 1.5 * 2^23: adding it rounds to an integer
  const Float8 n = (x * 1.44269504088896341f + shifter) - shifter;
  Float8 r = x - n * 0.693359375f;
  r = r - n * -2.12194440e-4f;
  const Float8 z = r * r;
  Float8 p = broadcast8(1.9875691500e-4f);
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  p = p * z + r + 1.f;
  const Int8 bits = (__builtin_convertvector(n, Int8) + 127) << 23;
  Float8 scale;
  std::memcpy(&scale, &bits, sizeof scale);
  const Float8 result = p * scale;
  return x < -87.3f ? Float8{} : result;
}

}  // namespace taptr
