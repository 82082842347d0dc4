#include "taptr/model/kernels/ms_deform_attn_cpu.h"

#include <ATen/Parallel.h>
#include <torch/csrc/autograd/custom_function.h>

#include <cmath>
#include <string>

#include "taptr/model/kernels/cpu_clones.h"
#include "taptr/model/kernels/float8.h"
#include "taptr/runtime/error.h"

namespace taptr {

namespace {

// floor(v) for v > -1 without a libm call. Truncating v + 1 floors, except
// where v + 1 rounds up to an integer: just below 0 (harmless, the weights
// come out the same) and for the largest float below a power of two (64 -
// 2^-18 + 1 rounds to 65), where a sample just inside the right or bottom
// edge of a map of that size got the corner index W (or H): a value of the
// next row, or a read and in training a write past the end of the values.
// The comparison corrects both (checked against floor for every float in
// (-1, 300)).
TAPTR_ALWAYS_INLINE inline int floor_above_minus_one(float v) {
  const int t = static_cast<int>(v + 1.f) - 1;
  return t - (static_cast<float>(t) > v);
}

// Weighted bilinear accumulation of one head of one query over all levels
// and points. D is a compile-time constant for the common head widths so
// that the channel loop vectorises. The sampling position ref * size + offset
// - 0.5 (pixel coordinates, align_corners=False) equals the official
// (ref + offset / size) * size - 0.5 up to float rounding; out-of-map
// corners get weight zero on a clamped address, so the inner loop has no
// branches.
template <int64_t kD>
TAPTR_ALWAYS_INLINE inline void accumulate_head(float* __restrict out, const float* __restrict ref,
                                                const float* __restrict off, const float* __restrict w,
                                                const float* const* bases, const int64_t* heights,
                                                const int64_t* widths, int64_t L, int64_t P, int64_t col_stride,
                                                int64_t dyn_d) {
  const int64_t D = kD > 0 ? kD : dyn_d;
  float acc[kD > 0 ? kD : 1];
  float* a = kD > 0 ? acc : out;
  for (int64_t d = 0; d < D; ++d) a[d] = 0.f;
  for (int64_t l = 0; l < L; ++l) {
    const int H = static_cast<int>(heights[l]), W = static_cast<int>(widths[l]);
    const float fH = static_cast<float>(H), fW = static_cast<float>(W);
    const float* __restrict base = bases[l];
    const int64_t row_stride = static_cast<int64_t>(W) * col_stride;
    const float rx = ref[0] * fW - 0.5f, ry = ref[1] * fH - 0.5f;
    for (int64_t p = 0; p < P; ++p) {
      const float x = rx + off[(l * P + p) * 2];
      const float y = ry + off[(l * P + p) * 2 + 1];
      if (!(x > -1.f && y > -1.f && x < fW && y < fH)) continue;
      const int x0 = floor_above_minus_one(x), y0 = floor_above_minus_one(y);
      const float ax = x - static_cast<float>(x0), ay = y - static_cast<float>(y0);
      const float aw = w[l * P + p];
      const float wx0 = x0 >= 0 ? 1.f - ax : 0.f, wx1 = x0 + 1 < W ? ax : 0.f;
      const float wy0 = y0 >= 0 ? (1.f - ay) * aw : 0.f, wy1 = y0 + 1 < H ? ay * aw : 0.f;
      const int64_t cx0 = x0 >= 0 ? x0 : 0, cx1 = x0 + 1 < W ? x0 + 1 : W - 1;
      const int64_t cy0 = y0 >= 0 ? y0 : 0, cy1 = y0 + 1 < H ? y0 + 1 : H - 1;
      const float* __restrict v00 = base + cy0 * row_stride + cx0 * col_stride;
      const float* __restrict v01 = base + cy0 * row_stride + cx1 * col_stride;
      const float* __restrict v10 = base + cy1 * row_stride + cx0 * col_stride;
      const float* __restrict v11 = base + cy1 * row_stride + cx1 * col_stride;
      const float k00 = wy0 * wx0, k01 = wy0 * wx1, k10 = wy1 * wx0, k11 = wy1 * wx1;
      for (int64_t d = 0; d < D; ++d) a[d] += k00 * v00[d] + k01 * v01[d] + k10 * v10[d] + k11 * v11[d];
    }
  }
  if (kD > 0)
    for (int64_t d = 0; d < D; ++d) out[d] = a[d];
}

constexpr int64_t kMaxLevels = 16;
constexpr int64_t kMaxWeightsPerHead = 256;

// Gradients of accumulate_head for one head of one query: g is the output
// gradient [D]. Writes the offset and weight gradients of every (level,
// point), adds the reference gradient (summed over levels and points) to
// g_ref, and scatters into the value gradients, which share the values'
// layout (gbases). The corner masks are those of the forward, so a corner
// outside the map gets neither value gradient nor a share of the location
// gradient, as in grid_sample's backward. For head widths that are a
// multiple of eight the sums over the channels run in eight lanes: summed
// one channel after the other (no reassociation without -ffast-math) they
// made this the slowest part of a training step.
template <int64_t kD>
TAPTR_ALWAYS_INLINE inline void backward_head(const float* __restrict g, const float* __restrict ref,
                                              const float* __restrict off, const float* __restrict w,
                                              const float* const* bases, float* const* gbases, const int64_t* heights,
                                              const int64_t* widths, int64_t L, int64_t P, int64_t col_stride,
                                              int64_t dyn_d, float* __restrict g_off, float* __restrict g_w,
                                              float* __restrict g_ref) {
  const int64_t D = kD > 0 ? kD : dyn_d;
  constexpr bool kLanes = kD > 0 && kD % 8 == 0;
  constexpr int64_t kVecs = kLanes ? kD / 8 : 1;
  Float8 gv[kVecs];
  if (kLanes)
    for (int64_t j = 0; j < kVecs; ++j) gv[j] = load8(g + 8 * j);
  for (int64_t l = 0; l < L; ++l) {
    const int H = static_cast<int>(heights[l]), W = static_cast<int>(widths[l]);
    const float fH = static_cast<float>(H), fW = static_cast<float>(W);
    const float* __restrict base = bases[l];
    float* __restrict gbase = gbases[l];
    const int64_t row_stride = static_cast<int64_t>(W) * col_stride;
    const float rx = ref[0] * fW - 0.5f, ry = ref[1] * fH - 0.5f;
    for (int64_t p = 0; p < P; ++p) {
      const int64_t k = l * P + p;
      const float x = rx + off[k * 2];
      const float y = ry + off[k * 2 + 1];
      g_off[k * 2] = 0.f;
      g_off[k * 2 + 1] = 0.f;
      g_w[k] = 0.f;
      if (!(x > -1.f && y > -1.f && x < fW && y < fH)) continue;
      const int x0 = floor_above_minus_one(x), y0 = floor_above_minus_one(y);
      const float ax = x - static_cast<float>(x0), ay = y - static_cast<float>(y0);
      const float aw = w[k];
      const bool in_x0 = x0 >= 0, in_x1 = x0 + 1 < W, in_y0 = y0 >= 0, in_y1 = y0 + 1 < H;
      const float wx0 = in_x0 ? 1.f - ax : 0.f, wx1 = in_x1 ? ax : 0.f;
      const float wy0 = in_y0 ? 1.f - ay : 0.f, wy1 = in_y1 ? ay : 0.f;
      const float dx0 = in_x0 ? -1.f : 0.f, dx1 = in_x1 ? 1.f : 0.f;
      const float dy0 = in_y0 ? -1.f : 0.f, dy1 = in_y1 ? 1.f : 0.f;
      const int64_t cx0 = in_x0 ? x0 : 0, cx1 = in_x1 ? x0 + 1 : W - 1;
      const int64_t cy0 = in_y0 ? y0 : 0, cy1 = in_y1 ? y0 + 1 : H - 1;
      const int64_t o00 = cy0 * row_stride + cx0 * col_stride, o01 = cy0 * row_stride + cx1 * col_stride;
      const int64_t o10 = cy1 * row_stride + cx0 * col_stride, o11 = cy1 * row_stride + cx1 * col_stride;
      const float* __restrict v00 = base + o00;
      const float* __restrict v01 = base + o01;
      const float* __restrict v10 = base + o10;
      const float* __restrict v11 = base + o11;
      // Corners clamped onto the same address get weight zero: their
      // additions below are exact no-ops.
      const float k00 = aw * wy0 * wx0, k01 = aw * wy0 * wx1, k10 = aw * wy1 * wx0, k11 = aw * wy1 * wx1;
      float* __restrict g00 = gbase + o00;
      float* __restrict g01 = gbase + o01;
      float* __restrict g10 = gbase + o10;
      float* __restrict g11 = gbase + o11;
      float gs = 0.f, gx = 0.f, gy = 0.f;
      if constexpr (kLanes) {
        Float8 s8{}, x8{}, y8{};
        for (int64_t j = 0; j < kVecs; ++j) {
          const Float8 a00 = load8(v00 + 8 * j), a01 = load8(v01 + 8 * j);
          const Float8 a10 = load8(v10 + 8 * j), a11 = load8(v11 + 8 * j);
          const Float8 top = wx0 * a00 + wx1 * a01, bottom = wx0 * a10 + wx1 * a11;
          s8 += gv[j] * (wy0 * top + wy1 * bottom);
          x8 += gv[j] * (wy0 * (dx0 * a00 + dx1 * a01) + wy1 * (dx0 * a10 + dx1 * a11));
          y8 += gv[j] * (dy0 * top + dy1 * bottom);
          store8(g00 + 8 * j, load8(g00 + 8 * j) + k00 * gv[j]);
          store8(g01 + 8 * j, load8(g01 + 8 * j) + k01 * gv[j]);
          store8(g10 + 8 * j, load8(g10 + 8 * j) + k10 * gv[j]);
          store8(g11 + 8 * j, load8(g11 + 8 * j) + k11 * gv[j]);
        }
        gs = sum8(s8);
        gx = sum8(x8);
        gy = sum8(y8);
      } else {
        for (int64_t d = 0; d < D; ++d) {
          const float top = wx0 * v00[d] + wx1 * v01[d], bottom = wx0 * v10[d] + wx1 * v11[d];
          gs += g[d] * (wy0 * top + wy1 * bottom);
          gx += g[d] * (wy0 * (dx0 * v00[d] + dx1 * v01[d]) + wy1 * (dx0 * v10[d] + dx1 * v11[d]));
          gy += g[d] * (dy0 * top + dy1 * bottom);
        }
        for (int64_t d = 0; d < D; ++d) g00[d] += k00 * g[d];
        for (int64_t d = 0; d < D; ++d) g01[d] += k01 * g[d];
        for (int64_t d = 0; d < D; ++d) g10[d] += k10 * g[d];
        for (int64_t d = 0; d < D; ++d) g11[d] += k11 * g[d];
      }
      g_w[k] = gs;
      g_off[k * 2] = aw * gx;
      g_off[k * 2 + 1] = aw * gy;
      g_ref[0] += aw * gx * fW;
      g_ref[1] += aw * gy * fH;
    }
  }
}

// The backward of one head (m) of one batch element (b) over all its
// queries. Cloned for AVX2 as sample_queries is.
TAPTR_CPU_CLONES
void backward_queries(int64_t b, int64_t m, int64_t Lq, int64_t M, int64_t L, int64_t P, int64_t D,
                      const float* values, float* grad_values, const int64_t* starts, const int64_t* heights,
                      const int64_t* widths, const float* gptr, const float* rptr, const float* optr,
                      const float* wptr, float* goptr, float* gwptr, float* grptr) {
  const float* bases[kMaxLevels];
  float* gbases[kMaxLevels];
  const int64_t col_stride = M * D;
  for (int64_t l = 0; l < L; ++l) {
    bases[l] = values + (starts[l] * M + m) * D;
    gbases[l] = grad_values + (starts[l] * M + m) * D;
  }
  for (int64_t q = 0; q < Lq; ++q) {
    const int64_t bqm = (b * Lq + q) * M + m;
    const float* g = gptr + bqm * D;
    const float* ref = rptr + (b * Lq + q) * 2;
    const float* off = optr + bqm * L * P * 2;
    const float* w = wptr + bqm * L * P;
    float* g_off = goptr + bqm * L * P * 2;
    float* g_w = gwptr + bqm * L * P;
    float* g_ref = grptr + bqm * 2;
    switch (D) {
      case 16: backward_head<16>(g, ref, off, w, bases, gbases, heights, widths, L, P, col_stride, D, g_off, g_w, g_ref); break;
      case 32: backward_head<32>(g, ref, off, w, bases, gbases, heights, widths, L, P, col_stride, D, g_off, g_w, g_ref); break;
      case 64: backward_head<64>(g, ref, off, w, bases, gbases, heights, widths, L, P, col_stride, D, g_off, g_w, g_ref); break;
      default: backward_head<0>(g, ref, off, w, bases, gbases, heights, widths, L, P, col_stride, D, g_off, g_w, g_ref); break;
    }
  }
}


// Softmax of one head's n attention logits into w. Eight at a time where n
// allows (n = 16 in every shipped configuration), so the encoder does not
// spend a separate LibTorch softmax pass over all its tokens.
TAPTR_ALWAYS_INLINE inline void softmax_weights(const float* __restrict logits, int64_t n, float* __restrict w) {
  float m = logits[0];
  for (int64_t k = 1; k < n; ++k) m = logits[k] > m ? logits[k] : m;
  float sum = 0.f;
  int64_t k = 0;
  for (; k + 8 <= n; k += 8) {
    const Float8 e = exp_nonpositive8(load8(logits + k) - m);
    store8(w + k, e);
    sum += sum8(e);
  }
  for (; k < n; ++k) {
    w[k] = std::exp(logits[k] - m);
    sum += w[k];
  }
  const float inv = 1.f / sum;
  for (k = 0; k < n; ++k) w[k] *= inv;
}

// Queries [begin, end) of the flattened batch, every head of each. Cloned
// for AVX2: on an AMD Zen 2 CPU (no AVX-512) the baseline build of this
// loop took over a third of the encoder's time (docs/performance.md).
TAPTR_CPU_CLONES
void sample_queries(int64_t begin, int64_t end, int64_t Lq, int64_t M, int64_t L, int64_t P, int64_t D,
                    const float* const* vptrs, const int64_t* starts, const int64_t* heights, const int64_t* widths,
                    const float* rptr, const float* optr_in, const float* wptr, bool weights_are_logits,
                    float* optr) {
  const float* bases[kMaxLevels];
  float softmaxed[kMaxWeightsPerHead];
  const int64_t col_stride = M * D;
  for (int64_t bq = begin; bq < end; ++bq) {
    const int64_t b = bq / Lq;
    for (int64_t m = 0; m < M; ++m) {
      for (int64_t l = 0; l < L; ++l) bases[l] = vptrs[b] + (starts[l] * M + m) * D;
      float* o = optr + (bq * M + m) * D;
      const float* ref = rptr + bq * 2;
      const float* off = optr_in + (bq * M + m) * L * P * 2;
      const float* w = wptr + (bq * M + m) * L * P;
      if (weights_are_logits) {
        softmax_weights(w, L * P, softmaxed);
        w = softmaxed;
      }
      switch (D) {
        case 16: accumulate_head<16>(o, ref, off, w, bases, heights, widths, L, P, col_stride, D); break;
        case 32: accumulate_head<32>(o, ref, off, w, bases, heights, widths, L, P, col_stride, D); break;
        case 64: accumulate_head<64>(o, ref, off, w, bases, heights, widths, L, P, col_stride, D); break;
        default: accumulate_head<0>(o, ref, off, w, bases, heights, widths, L, P, col_stride, D); break;
      }
    }
  }
}

struct SampleFunction : public torch::autograd::Function<SampleFunction> {
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, at::TensorList values, int64_t heads,
                               const torch::Tensor& reference, const torch::Tensor& offsets,
                               const torch::Tensor& weights, const FeatureLevels& levels) {
    std::vector<torch::Tensor> vs(values.begin(), values.end());
    torch::autograd::variable_list saved(vs.begin(), vs.end());
    saved.push_back(reference);
    saved.push_back(offsets);
    saved.push_back(weights);
    ctx->save_for_backward(saved);
    ctx->saved_data["heads"] = heads;
    ctx->saved_data["heights"] = levels.heights;
    ctx->saved_data["widths"] = levels.widths;
    ctx->saved_data["starts"] = levels.starts;
    return ms_deform_attn_sample_cpu(vs, heads, reference, offsets, weights, levels);
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad_outputs) {
    auto saved = ctx->get_saved_variables();
    const int64_t B = static_cast<int64_t>(saved.size()) - 3;
    auto reference = saved[B].contiguous(), offsets = saved[B + 1].contiguous(), weights = saved[B + 2].contiguous();
    const int64_t M = ctx->saved_data["heads"].toInt();
    const auto heights = ctx->saved_data["heights"].toIntVector();
    const auto widths = ctx->saved_data["widths"].toIntVector();
    const auto starts = ctx->saved_data["starts"].toIntVector();
    const int64_t Lq = offsets.size(1), L = offsets.size(3), P = offsets.size(4);
    const int64_t D = saved[0].size(-1) / M;
    auto grad = grad_outputs[0].contiguous();  // [B, Lq, M*D]

    std::vector<torch::Tensor> values, grad_values;
    std::vector<const float*> vptrs;
    std::vector<float*> gvptrs;
    for (int64_t b = 0; b < B; ++b) {
      values.push_back(saved[b].contiguous());
      vptrs.push_back(values.back().data_ptr<float>());
      grad_values.push_back(torch::zeros_like(values.back()));
      gvptrs.push_back(grad_values.back().data_ptr<float>());
    }
    auto grad_offsets = torch::empty_like(offsets);
    auto grad_weights = torch::empty_like(weights);
    auto grad_ref_heads = torch::zeros({B, Lq, M, 2}, reference.options());  // summed over heads below
    const float* gptr = grad.data_ptr<float>();
    const float* rptr = reference.data_ptr<float>();
    const float* optr = offsets.data_ptr<float>();
    const float* wptr = weights.data_ptr<float>();
    float* goptr = grad_offsets.data_ptr<float>();
    float* gwptr = grad_weights.data_ptr<float>();
    float* grptr = grad_ref_heads.data_ptr<float>();

    // One task per (batch element, head): the heads write disjoint channels
    // of the value gradients, so the scatter needs no atomics.
    if (L > kMaxLevels) throw Error("deformable attention: more than " + std::to_string(kMaxLevels) + " feature levels");
    at::parallel_for(0, B * M, 1, [&](int64_t begin, int64_t end) {
      for (int64_t bm = begin; bm < end; ++bm)
        backward_queries(bm / M, bm % M, Lq, M, L, P, D, vptrs[bm / M], gvptrs[bm / M], starts.data(), heights.data(),
                         widths.data(), gptr, rptr, optr, wptr, goptr, gwptr, grptr);
    });

    torch::autograd::variable_list out(grad_values.begin(), grad_values.end());
    out.push_back(torch::Tensor());  // heads
    out.push_back(grad_ref_heads.sum(2).view(saved[B].sizes()));
    out.push_back(grad_offsets.view(saved[B + 1].sizes()));
    out.push_back(grad_weights.view(saved[B + 2].sizes()));
    out.push_back(torch::Tensor());  // levels
    return out;
  }
};

}  // namespace

torch::Tensor ms_deform_attn_sample_cpu_differentiable(const std::vector<torch::Tensor>& values, int64_t heads,
                                                       const torch::Tensor& reference, const torch::Tensor& offsets,
                                                       const torch::Tensor& weights, const FeatureLevels& levels) {
  return SampleFunction::apply(at::TensorList(values), heads, reference, offsets, weights, levels);
}

namespace {

torch::Tensor sample(const std::vector<torch::Tensor>& values_in, int64_t heads, const torch::Tensor& reference_in,
                     const torch::Tensor& offsets_in, const torch::Tensor& weights_in, bool weights_are_logits,
                     const FeatureLevels& levels) {
  auto reference = reference_in.contiguous();
  auto offsets = offsets_in.contiguous();
  auto weights = weights_in.contiguous();
  const int64_t B = offsets.size(0), Lq = offsets.size(1), L = offsets.size(3), P = offsets.size(4);
  const int64_t M = heads, D = values_in.at(0).size(-1) / heads;
  std::vector<torch::Tensor> values;
  std::vector<const float*> vptrs;
  for (const auto& v : values_in) {
    values.push_back(v.contiguous());
    vptrs.push_back(values.back().data_ptr<float>());
  }
  auto out = torch::empty({B, Lq, M, D}, offsets.options());

  const float* rptr = reference.data_ptr<float>();
  const float* optr_in = offsets.data_ptr<float>();
  const float* wptr = weights.data_ptr<float>();
  float* optr = out.data_ptr<float>();
  const int64_t* heights = levels.heights.data();
  const int64_t* widths = levels.widths.data();
  if (L > kMaxLevels) throw Error("deformable attention: more than " + std::to_string(kMaxLevels) + " feature levels");
  if (weights_are_logits && L * P > kMaxWeightsPerHead)
    throw Error("deformable attention: more than " + std::to_string(kMaxWeightsPerHead) + " samples per head");

  at::parallel_for(0, B * Lq, 16, [&](int64_t begin, int64_t end) {
    sample_queries(begin, end, Lq, M, L, P, D, vptrs.data(), levels.starts.data(), heights, widths, rptr, optr_in,
                   wptr, weights_are_logits, optr);
  });
  return out.view({B, Lq, M * D});
}

}  // namespace

torch::Tensor ms_deform_attn_sample_cpu(const std::vector<torch::Tensor>& values, int64_t heads,
                                        const torch::Tensor& reference, const torch::Tensor& offsets,
                                        const torch::Tensor& weights, const FeatureLevels& levels) {
  return sample(values, heads, reference, offsets, weights, false, levels);
}

torch::Tensor ms_deform_attn_sample_cpu_from_logits(const std::vector<torch::Tensor>& values, int64_t heads,
                                                    const torch::Tensor& reference, const torch::Tensor& offsets,
                                                    const torch::Tensor& logits, const FeatureLevels& levels) {
  return sample(values, heads, reference, offsets, logits, true, levels);
}

}  // namespace taptr
