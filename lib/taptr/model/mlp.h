// Linear layers with ReLU in between and none after the last: the official
// MLP class (registered as layers.{i}) and the two-layer nn.Sequential form
// (registered as {0}, {2} with the ReLU at {1}).
#pragma once

#include <torch/torch.h>

#include <vector>

namespace taptr {

class MLPImpl : public torch::nn::Module {
 public:
  MLPImpl(int64_t in_dim, int64_t hidden_dim, int64_t out_dim, int64_t num_layers);
  torch::Tensor forward(torch::Tensor x);
  torch::nn::ModuleList layers{nullptr};

 private:
  std::vector<torch::nn::Linear> linears_;
};
TORCH_MODULE(MLP);

// nn.Sequential(Linear(in, hidden), ReLU, Linear(hidden, out)).
torch::nn::Sequential two_layer_sequential(int64_t in_dim, int64_t hidden_dim, int64_t out_dim);
// Its forward, with the linear layers through linear_rows (kernels/fast_linear.h).
torch::Tensor two_layer_forward(const torch::nn::Sequential& seq, const torch::Tensor& x);

}  // namespace taptr
