#include "taptr/model/kernels/sine_encode_cpu.h"

#include <ATen/Parallel.h>

#include <cmath>

#include "taptr/model/kernels/cpu_clones.h"
#include "taptr/runtime/error.h"

namespace taptr {

namespace {

// x = q*pi + r with |r| <= pi/2, sin(x) = (-1)^q sin(r). pi in three parts of
// at most 12 significant bits each (Cody and Waite), so q*part is exact for
// |q| < 2^11 and r keeps its precision without a fused multiply-add.
constexpr float kInvPi = 0.318309886183790671538f;
constexpr float kPiA = 3.140625f;
constexpr float kPiB = 9.67502593994140625e-4f;
constexpr float kPiC = 1.509957990978376432e-7f;

TAPTR_ALWAYS_INLINE inline float sine(float x) {
  // Nearest integer by truncation (vectorises where floor may not).
  const int qi = static_cast<int>(x * kInvPi + (x >= 0.f ? 0.5f : -0.5f));
  const float q = static_cast<float>(qi);
  float r = x - q * kPiA;
  r = r - q * kPiB;
  r = r - q * kPiC;
  // Taylor series of sin(r) through r^13: the truncation is below 7e-10
  // for |r| <= pi/2, under the float rounding of the result.
  const float r2 = r * r;
  float p = 1.f / 6227020800.f;
  p = p * r2 - 1.f / 39916800.f;
  p = p * r2 + 1.f / 362880.f;
  p = p * r2 - 1.f / 5040.f;
  p = p * r2 + 1.f / 120.f;
  p = p * r2 - 1.f / 6.f;
  const float s = r + r * r2 * p;
  return (qi & 1) ? -s : s;
}

TAPTR_CPU_CLONES
void encode_rows(const float* __restrict values, const float* __restrict dim_t, const float* __restrict phase,
                 float* __restrict out, int64_t begin, int64_t end, int64_t F) {
  for (int64_t i = begin; i < end; ++i) {
    const float v = values[i];
    float* __restrict o = out + i * F;
    for (int64_t k = 0; k < F; ++k) o[k] = sine(v / dim_t[k] + phase[k]);
  }
}

}  // namespace

float sine_for_encoding(float x) { return sine(x); }

torch::Tensor sine_encode_cpu(const torch::Tensor& values, const torch::Tensor& dim_t, const torch::Tensor& phase) {
  if (values.scalar_type() != torch::kFloat32 || dim_t.scalar_type() != torch::kFloat32 ||
      phase.scalar_type() != torch::kFloat32 || dim_t.dim() != 1 || !phase.sizes().equals(dim_t.sizes()))
    throw Error("sine encoding: float32 values, and float32 frequencies and phases of one length, are required");
  auto v = values.contiguous();
  auto d = dim_t.contiguous();
  auto p = phase.contiguous();
  const int64_t F = d.size(0), M = v.numel();
  std::vector<int64_t> shape(v.sizes().begin(), v.sizes().end());
  shape.push_back(F);
  auto out = torch::empty(shape, v.options());
  const float* vp = v.data_ptr<float>();
  const float* dp = d.data_ptr<float>();
  const float* pp = p.data_ptr<float>();
  float* op = out.data_ptr<float>();
  at::parallel_for(0, M, 64, [&](int64_t begin, int64_t end) { encode_rows(vp, dp, pp, op, begin, end, F); });
  return out;
}

}  // namespace taptr
