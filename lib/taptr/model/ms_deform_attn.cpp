#include "taptr/model/ms_deform_attn.h"

#include "taptr/model/kernels/fast_linear.h"
#include "taptr/model/kernels/ms_deform_attn_cpu.h"
#include "taptr/runtime/error.h"

namespace taptr {

MSDeformAttnImpl::MSDeformAttnImpl(int64_t d_model, int64_t n_levels, int64_t n_heads, int64_t n_points)
    : d_model_(d_model), n_levels_(n_levels), n_heads_(n_heads), n_points_(n_points) {
  sampling_offsets = register_module("sampling_offsets", torch::nn::Linear(d_model, n_heads * n_levels * n_points * 2));
  attention_weights = register_module("attention_weights", torch::nn::Linear(d_model, n_heads * n_levels * n_points));
  value_proj = register_module("value_proj", torch::nn::Linear(d_model, d_model));
  output_proj = register_module("output_proj", torch::nn::Linear(d_model, d_model));
}

torch::Tensor MSDeformAttnImpl::project_value(const torch::Tensor& value_tokens) {
  return linear_rows(value_tokens, value_proj);
}

torch::Tensor MSDeformAttnImpl::forward(const torch::Tensor& query, const torch::Tensor& reference,
                                        const std::vector<torch::Tensor>& values, const FeatureLevels& levels) {
  namespace F = torch::nn::functional;
  const int64_t B = query.size(0), Lq = query.size(1);
  const int64_t M = n_heads_, L = n_levels_, P = n_points_, D = d_model_ / n_heads_;
  if (levels.count() != L || static_cast<int64_t>(values.size()) != B)
    throw Error("deformable attention: values do not match the batch or the feature levels");
  for (const auto& v : values)
    if (v.dim() != 2 || v.size(0) != levels.tokens || v.size(1) != d_model_)
      throw Error("deformable attention: value tokens do not match the feature levels");

  auto offsets = linear_rows(query, sampling_offsets).view({B, Lq, M, L, P, 2});
  auto logits = linear_rows(query, attention_weights);

  // On CPU the direct kernels: for inference (the softmax inside), and with
  // their own backward for training. Other devices: the grid_sample
  // formulation, which autograd differentiates.
  bool needs_grad = torch::GradMode::is_enabled() && (offsets.requires_grad() || logits.requires_grad() ||
                                                      reference.requires_grad());
  for (const auto& v : values) needs_grad = needs_grad || (torch::GradMode::is_enabled() && v.requires_grad());
  const bool cpu_kernels = !use_grid_sample_ && query.device().is_cpu() && query.scalar_type() == torch::kFloat32;
  if (cpu_kernels && !needs_grad)
    return linear_rows(
        ms_deform_attn_sample_cpu_from_logits(values, M, reference, offsets, logits.view({B, Lq, M, L, P}), levels),
        output_proj);
  auto weights = torch::softmax(logits.view({B, Lq, M, L * P}), -1);
  if (cpu_kernels) {
    auto w5 = weights.view({B, Lq, M, L, P});
    return linear_rows(ms_deform_attn_sample_cpu_differentiable(values, M, reference, offsets, w5, levels), output_proj);
  }

  auto opts = query.options();
  std::vector<float> norm_data;
  for (int64_t l = 0; l < L; ++l) {
    norm_data.push_back(static_cast<float>(levels.widths[l]));
    norm_data.push_back(static_cast<float>(levels.heights[l]));
  }
  auto normalizer = torch::tensor(norm_data, opts.device(torch::kCPU)).to(opts.device()).view({1, 1, 1, L, 1, 2});
  auto locations = reference.view({B, Lq, 1, 1, 1, 2}) + offsets / normalizer;  // [B, Lq, M, L, P, 2]
  auto grids = (2 * locations - 1);  // [B, Lq, M, L, P, 2]
  auto w = weights.view({B, Lq, M, L * P}).transpose(1, 2).reshape({B, M, 1, Lq, L * P});
  std::vector<torch::Tensor> outs;
  for (int64_t b = 0; b < B; ++b) {
    auto value = values[b].view({levels.tokens, M, D});
    auto g = grids[b].transpose(0, 1);  // [M, Lq, L, P, 2]
    std::vector<torch::Tensor> sampled;
    for (int64_t l = 0; l < L; ++l) {
      auto v = value.narrow(0, levels.starts[l], levels.size(l))  // [HW, M, D]
                   .permute({1, 2, 0})
                   .reshape({M, D, levels.heights[l], levels.widths[l]});
      sampled.push_back(F::grid_sample(v, g.select(2, l),  // [M, Lq, P, 2]
                                       F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(false)));
    }
    // [M, D, Lq, L*P] weighted by [M, 1, Lq, L*P]
    auto stacked = torch::stack(sampled, -2).flatten(-2);
    outs.push_back((stacked * w[b]).sum(-1).view({M * D, Lq}).t());
  }
  return output_proj(torch::stack(outs, 0));
}

}  // namespace taptr
