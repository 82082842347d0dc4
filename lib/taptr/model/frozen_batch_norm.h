// BatchNorm with frozen statistics and affine (DETR's FrozenBatchNorm2d): all
// four tensors are buffers, as in the official state_dict.
#pragma once

#include <mutex>

#include <torch/torch.h>

namespace taptr {

class FrozenBatchNorm2dImpl : public torch::nn::Module {
 public:
  explicit FrozenBatchNorm2dImpl(int64_t channels);
  torch::Tensor forward(const torch::Tensor& x);

  // A bias-free convolution with weight conv_weight [out, in, kh, kw]
  // followed by this normalisation, as one convolution: {weight * scale,
  // shift}. For inference; kept while neither weights nor buffers change.
  std::pair<torch::Tensor, torch::Tensor> folded_into(const torch::Tensor& conv_weight);

  torch::Tensor weight, bias, running_mean, running_var;

 private:
  std::pair<torch::Tensor, torch::Tensor> scale_shift() const;

  std::mutex folded_mutex_;  // trackers may share one model across threads
  torch::Tensor folded_weight_, folded_bias_;
  std::vector<std::pair<const void*, int64_t>> folded_key_;
};
TORCH_MODULE(FrozenBatchNorm2d);

}  // namespace taptr
