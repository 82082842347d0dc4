#include "taptr/model/backbone.h"

#include "taptr/model/kernels/cpu_inference.h"
#include "taptr/model/kernels/max_pool_cpu.h"

namespace taptr {

namespace {

// A convolution (padding kernel/2, no bias) and the FrozenBatchNorm after
// it. At CPU inference they run as one oneDNN convolution with the
// normalisation folded into weight and bias: that saves two passes over the
// activations per convolution, and oneDNN is faster than the slow_conv2d
// path LibTorch picks for the small late stages (0.37 -> 0.22 ms for 128
// channels at 10x10, one thread). Folding changes the rounding only.
torch::Tensor conv_bn(torch::nn::Conv2dImpl& c, FrozenBatchNorm2dImpl& bn, const torch::Tensor& x) {
  if (onednn_conv_applies(x, c.weight)) {
    auto [weight, bias] = bn.folded_into(c.weight);
    return onednn_conv(x, weight, bias, c.options.stride());
  }
  return bn.forward(c.forward(x));
}

// relu(x), in place at inference: x is always a fresh convolution output or
// sum here, which nothing else holds, and the pass then allocates nothing.
torch::Tensor relu_fresh(torch::Tensor x) {
  if (cpu_float_inference(x, x)) return x.relu_();
  return torch::relu(x);
}

// relu(out + identity), in place at inference as relu_fresh.
torch::Tensor add_relu_fresh(torch::Tensor out, const torch::Tensor& identity) {
  if (cpu_float_inference(out, identity)) return out.add_(identity).relu_();
  return torch::relu(out + identity);
}

// The identity branch of a block that changes shape: 1x1 convolution + BN.
torch::Tensor downsample_forward(torch::nn::Sequential& seq, const torch::Tensor& x) {
  return conv_bn(*seq[0]->as<torch::nn::Conv2dImpl>(), *seq[1]->as<FrozenBatchNorm2dImpl>(), x);
}

// The stem's 3x3/2 max pooling. At one thread LibTorch's CPU kernel for a
// contiguous (NCHW) batch of one takes 1.3 ms for [1, 32, 80, 80] and 3.6 ms
// for [1, 32, 128, 128] (a 256x256 input); oneDNN's takes 0.08 ms for the
// first but 8 ms for the second; the direct kernel 0.03 and 0.07 ms. The
// maximum is exact, so all give the same values. Training keeps max_pool2d.
torch::Tensor stem_max_pool(const torch::Tensor& x) {
  if (cpu_float_inference(x, x)) return max_pool_3x3_s2_cpu(x);
  return torch::max_pool2d(x, 3, 2, 1);
}

torch::nn::Conv2d conv(int64_t in, int64_t out, int64_t k, int64_t stride, int64_t pad) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, k).stride(stride).padding(pad).bias(false));
}

torch::nn::Sequential make_downsample(int64_t in, int64_t out, int64_t stride) {
  torch::nn::Sequential seq;
  seq->push_back(conv(in, out, 1, stride, 0));
  seq->push_back(FrozenBatchNorm2d(out));
  return seq;
}

}  // namespace

BasicBlockImpl::BasicBlockImpl(int64_t in_channels, int64_t planes, int64_t stride) {
  conv1 = register_module("conv1", conv(in_channels, planes, 3, stride, 1));
  bn1 = register_module("bn1", FrozenBatchNorm2d(planes));
  conv2 = register_module("conv2", conv(planes, planes, 3, 1, 1));
  bn2 = register_module("bn2", FrozenBatchNorm2d(planes));
  if (stride != 1 || in_channels != planes)
    downsample = register_module("downsample", make_downsample(in_channels, planes, stride));
}

torch::Tensor BasicBlockImpl::forward(const torch::Tensor& x) {
  auto out = relu_fresh(conv_bn(*conv1, *bn1, x));
  out = conv_bn(*conv2, *bn2, out);
  auto identity = downsample ? downsample_forward(downsample, x) : x;
  return add_relu_fresh(out, identity);
}

BottleneckImpl::BottleneckImpl(int64_t in_channels, int64_t planes, int64_t stride) {
  const int64_t out_channels = planes * 4;
  conv1 = register_module("conv1", conv(in_channels, planes, 1, 1, 0));
  bn1 = register_module("bn1", FrozenBatchNorm2d(planes));
  conv2 = register_module("conv2", conv(planes, planes, 3, stride, 1));
  bn2 = register_module("bn2", FrozenBatchNorm2d(planes));
  conv3 = register_module("conv3", conv(planes, out_channels, 1, 1, 0));
  bn3 = register_module("bn3", FrozenBatchNorm2d(out_channels));
  if (stride != 1 || in_channels != out_channels)
    downsample = register_module("downsample", make_downsample(in_channels, out_channels, stride));
}

torch::Tensor BottleneckImpl::forward(const torch::Tensor& x) {
  auto out = relu_fresh(conv_bn(*conv1, *bn1, x));
  out = relu_fresh(conv_bn(*conv2, *bn2, out));
  out = conv_bn(*conv3, *bn3, out);
  auto identity = downsample ? downsample_forward(downsample, x) : x;
  return add_relu_fresh(out, identity);
}

ResNetBodyImpl::ResNetBodyImpl(const ModelConfig& config) : return_stages_(config.return_interm_indices) {
  static const std::map<std::string, std::vector<int>> kBlocks = {
      {"resnet18", {2, 2, 2, 2}}, {"resnet34", {3, 4, 6, 3}},
      {"resnet50", {3, 4, 6, 3}}, {"resnet101", {3, 4, 23, 3}}};
  const auto& blocks = kBlocks.at(config.backbone);
  const bool bottleneck = config.backbone_is_bottleneck();
  const int64_t width = config.backbone_base_width;
  conv1 = register_module("conv1", conv(3, width, 7, 2, 3));
  bn1 = register_module("bn1", FrozenBatchNorm2d(width));
  int64_t in_channels = width;
  for (int stage = 0; stage < 4; ++stage) {
    const int64_t planes = width << stage;
    const int64_t stride = stage == 0 ? 1 : 2;
    torch::nn::Sequential layer;
    for (int b = 0; b < blocks[stage]; ++b) {
      const int64_t s = b == 0 ? stride : 1;
      if (bottleneck) {
        layer->push_back(Bottleneck(in_channels, planes, s));
        in_channels = planes * 4;
      } else {
        layer->push_back(BasicBlock(in_channels, planes, s));
        in_channels = planes;
      }
    }
    layers_.push_back(register_module("layer" + std::to_string(stage + 1), layer));
  }
}

std::vector<torch::Tensor> ResNetBodyImpl::forward(const torch::Tensor& x) {
  auto y = relu_fresh(conv_bn(*conv1, *bn1, x));
  y = stem_max_pool(y);
  std::vector<torch::Tensor> outs;
  const int last = return_stages_.back();
  for (int stage = 0; stage <= last; ++stage) {
    y = layers_[stage]->forward(y);
    for (int s : return_stages_)
      if (s == stage) outs.push_back(y);
  }
  return outs;
}

BackboneImpl::BackboneImpl(const ModelConfig& config) {
  body = register_module("body", ResNetBody(config));
}

}  // namespace taptr
