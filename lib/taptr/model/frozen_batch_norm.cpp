#include "taptr/model/frozen_batch_norm.h"

namespace taptr {

FrozenBatchNorm2dImpl::FrozenBatchNorm2dImpl(int64_t channels) {
  weight = register_buffer("weight", torch::ones({channels}));
  bias = register_buffer("bias", torch::zeros({channels}));
  running_mean = register_buffer("running_mean", torch::zeros({channels}));
  running_var = register_buffer("running_var", torch::ones({channels}));
}

std::pair<torch::Tensor, torch::Tensor> FrozenBatchNorm2dImpl::scale_shift() const {
  // Same operation order as the official module: y = x*scale + (b - rm*scale).
  const double eps = 1e-5;
  auto scale = weight * (running_var + eps).rsqrt();
  auto shift = bias - running_mean * scale;
  return {scale, shift};
}

torch::Tensor FrozenBatchNorm2dImpl::forward(const torch::Tensor& x) {
  auto [scale, shift] = scale_shift();
  return x * scale.view({1, -1, 1, 1}) + shift.view({1, -1, 1, 1});
}

std::pair<torch::Tensor, torch::Tensor> FrozenBatchNorm2dImpl::folded_into(const torch::Tensor& conv_weight) {
  std::vector<std::pair<const void*, int64_t>> key;
  auto add_key = [&](const torch::Tensor& t) { key.emplace_back(t.data_ptr(), t._version()); };
  add_key(conv_weight);
  for (const auto& t : {weight, bias, running_mean, running_var}) add_key(t);
  std::lock_guard<std::mutex> lock(folded_mutex_);
  if (key != folded_key_) {
    torch::NoGradGuard no_grad;
    auto [scale, shift] = scale_shift();
    folded_weight_ = (conv_weight * scale.view({-1, 1, 1, 1})).contiguous();
    folded_bias_ = shift.contiguous();
    folded_key_ = std::move(key);
  }
  return {folded_weight_, folded_bias_};
}

}  // namespace taptr
