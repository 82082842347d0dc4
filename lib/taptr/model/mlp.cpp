#include "taptr/model/mlp.h"

#include "taptr/model/kernels/fast_linear.h"

namespace taptr {

MLPImpl::MLPImpl(int64_t in_dim, int64_t hidden_dim, int64_t out_dim, int64_t num_layers) {
  layers = register_module("layers", torch::nn::ModuleList());
  for (int64_t i = 0; i < num_layers; ++i) {
    const int64_t in = i == 0 ? in_dim : hidden_dim;
    const int64_t out = i == num_layers - 1 ? out_dim : hidden_dim;
    linears_.emplace_back(torch::nn::Linear(in, out));
    layers->push_back(linears_.back());
  }
}

torch::Tensor MLPImpl::forward(torch::Tensor x) {
  for (size_t i = 0; i < linears_.size(); ++i)
    x = i + 1 < linears_.size() ? linear_relu_rows(x, linears_[i]) : linear_rows(x, linears_[i]);
  return x;
}

torch::nn::Sequential two_layer_sequential(int64_t in_dim, int64_t hidden_dim, int64_t out_dim) {
  return torch::nn::Sequential(torch::nn::Linear(in_dim, hidden_dim), torch::nn::ReLU(),
                               torch::nn::Linear(hidden_dim, out_dim));
}

torch::Tensor two_layer_forward(const torch::nn::Sequential& seq, const torch::Tensor& x) {
  auto first = seq->ptr(0)->as<torch::nn::LinearImpl>();
  auto second = seq->ptr(2)->as<torch::nn::LinearImpl>();
  auto hidden = linear_relu_rows(x, first->weight, first->bias);
  return linear_rows(hidden, second->weight, second->bias);
}

}  // namespace taptr
