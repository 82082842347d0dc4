// ResNet-18/34/50/101 (torchvision layout, v1.5 strides) with frozen
// BatchNorm. Registered as backbone.0.body.* like the official Joiner.
#pragma once

#include <torch/torch.h>

#include <vector>

#include "taptr/io/config.h"
#include "taptr/model/frozen_batch_norm.h"

namespace taptr {

// Two 3x3 convolutions (resnet18/34).
class BasicBlockImpl : public torch::nn::Module {
 public:
  BasicBlockImpl(int64_t in_channels, int64_t planes, int64_t stride);
  torch::Tensor forward(const torch::Tensor& x);

  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr};
  FrozenBatchNorm2d bn1{nullptr}, bn2{nullptr};
  torch::nn::Sequential downsample{nullptr};
};
TORCH_MODULE(BasicBlock);

// 1x1 - 3x3 (strided) - 1x1 with expansion 4 (resnet50/101).
class BottleneckImpl : public torch::nn::Module {
 public:
  BottleneckImpl(int64_t in_channels, int64_t planes, int64_t stride);
  torch::Tensor forward(const torch::Tensor& x);

  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr}, conv3{nullptr};
  FrozenBatchNorm2d bn1{nullptr}, bn2{nullptr}, bn3{nullptr};
  torch::nn::Sequential downsample{nullptr};
};
TORCH_MODULE(Bottleneck);

class ResNetBodyImpl : public torch::nn::Module {
 public:
  explicit ResNetBodyImpl(const ModelConfig& config);
  // Outputs of the stages listed in return_interm_indices (layer1..layer4).
  std::vector<torch::Tensor> forward(const torch::Tensor& x);

 private:
  std::vector<int> return_stages_;
  torch::nn::Conv2d conv1{nullptr};
  FrozenBatchNorm2d bn1{nullptr};
  std::vector<torch::nn::Sequential> layers_;
};
TORCH_MODULE(ResNetBody);

// "backbone.0" of the official Joiner: holds the body.
class BackboneImpl : public torch::nn::Module {
 public:
  explicit BackboneImpl(const ModelConfig& config);
  ResNetBody body{nullptr};
};
TORCH_MODULE(Backbone);

}  // namespace taptr
