// BatchNorm with frozen statistics and affine (DETR's FrozenBatchNorm2d): all
// four tensors are buffers, as in the official state_dict.
#pragma once

#include <torch/torch.h>

namespace taptr {

class FrozenBatchNorm2dImpl : public torch::nn::Module {
 public:
  explicit FrozenBatchNorm2dImpl(int64_t channels);
  torch::Tensor forward(const torch::Tensor& x);

  torch::Tensor weight, bias, running_mean, running_var;
};
TORCH_MODULE(FrozenBatchNorm2d);

}  // namespace taptr
