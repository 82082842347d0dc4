#include "taptr/model/kernels/residual_norm_cpu.h"

#include <ATen/Parallel.h>

#include <cmath>

#include "taptr/model/kernels/cpu_clones.h"
#include "taptr/model/kernels/cpu_inference.h"
#include "taptr/model/kernels/float8.h"

namespace taptr {

namespace {

constexpr int64_t kMaxDims = 4;
constexpr int64_t kMaxChannels = 1024;

// Element offset of row r of a tensor whose last dimension is contiguous.
struct RowAddress {
  int64_t dims = 0;
  int64_t sizes[kMaxDims - 1] = {};
  int64_t strides[kMaxDims - 1] = {};

  explicit RowAddress(const torch::Tensor& t) : dims(t.dim() - 1) {
    for (int64_t d = 0; d < dims; ++d) {
      sizes[d] = t.size(d);
      strides[d] = t.stride(d);
    }
  }
  TAPTR_ALWAYS_INLINE inline int64_t operator()(int64_t r) const {
    int64_t off = 0;
    for (int64_t d = dims - 1; d >= 0; --d) {
      off += (r % sizes[d]) * strides[d];
      r /= sizes[d];
    }
    return off;
  }
};

// Rows [begin, end): the sum, its mean, the variance from the deviations
// (a second pass over the kept sum, free of cancellation), the affine map.
TAPTR_CPU_CLONES
void norm_rows(int64_t begin, int64_t end, int64_t C, const float* x, const RowAddress& xa, const float* y,
               const RowAddress& ya, const float* w, const float* b, float eps, float* out) {
  alignas(32) float sum_row[kMaxChannels];
  const float inv_c = 1.f / static_cast<float>(C);
  for (int64_t r = begin; r < end; ++r) {
    const float* xr = x + xa(r);
    const float* yr = y + ya(r);
    Float8 acc{};
    for (int64_t c = 0; c < C; c += 8) {
      const Float8 v = load8(xr + c) + load8(yr + c);
      store8(sum_row + c, v);
      acc += v;
    }
    const float mean = sum8(acc) * inv_c;
    Float8 sq{};
    for (int64_t c = 0; c < C; c += 8) {
      const Float8 d = load8(sum_row + c) - mean;
      sq += d * d;
    }
    const float rstd = 1.f / std::sqrt(sum8(sq) * inv_c + eps);
    float* o = out + r * C;
    for (int64_t c = 0; c < C; c += 8) store8(o + c, (load8(sum_row + c) - mean) * rstd * load8(w + c) + load8(b + c));
  }
}

bool kernel_applies(const torch::Tensor& x, const torch::Tensor& y, const torch::nn::LayerNorm& norm) {
  const auto& opt = norm->options;
  if (!opt.elementwise_affine() || opt.normalized_shape().size() != 1) return false;
  if (!cpu_float_inference(x, norm->weight) || !cpu_float_inference(y, norm->weight)) return false;
  if (torch::GradMode::is_enabled() && norm->bias.requires_grad()) return false;
  const int64_t C = x.size(-1);
  return x.sizes() == y.sizes() && x.dim() >= 1 && x.dim() <= kMaxDims && C == opt.normalized_shape()[0] &&
         C % 8 == 0 && C <= kMaxChannels && x.stride(-1) == 1 && y.stride(-1) == 1 && x.numel() > 0;
}

}  // namespace

torch::Tensor residual_layer_norm(const torch::Tensor& x, const torch::Tensor& y, const torch::nn::LayerNorm& norm,
                                  const torch::Tensor& out) {
  if (!kernel_applies(x, y, norm)) {
    const auto& opt = norm->options;
    auto r = torch::layer_norm(x + y, opt.normalized_shape(), norm->weight, norm->bias, opt.eps());
    if (!out.defined()) return r;
    out.copy_(r);
    return out;
  }
  const int64_t C = x.size(-1), rows = x.numel() / C;
  auto result = out.defined() ? out : torch::empty(x.sizes(), x.options());
  TORCH_CHECK(result.is_contiguous() && result.sizes() == x.sizes(), "residual_layer_norm: bad output tensor");
  const RowAddress xa(x), ya(y);
  const float* xp = x.data_ptr<float>();
  const float* yp = y.data_ptr<float>();
  const auto w = norm->weight.contiguous(), b = norm->bias.contiguous();
  const float* wp = w.data_ptr<float>();
  const float* bp = b.data_ptr<float>();
  const float eps = static_cast<float>(norm->options.eps());
  float* op = result.data_ptr<float>();
  at::parallel_for(0, rows, 64, [&](int64_t begin, int64_t end) { norm_rows(begin, end, C, xp, xa, yp, ya, wp, bp, eps, op); });
  return result;
}

}  // namespace taptr
