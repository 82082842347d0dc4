#include "taptr/model/feed_forward_cpu.h"

#include <torch/csrc/autograd/custom_function.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>

#include "taptr/error.h"

namespace taptr {

namespace {

// Rows per block: the hidden block (rows x hidden floats, 1 MB at 256
// hidden channels) stays in the cache between its products.
constexpr int64_t kRowsPerBlock = 1024;

// hidden = relu(x W1^T + b1) for one block of rows, into `out` [n, hidden].
void hidden_block(const torch::Tensor& x, const torch::Tensor& w1, const torch::Tensor& b1, torch::Tensor& out) {
  if (b1.defined())
    at::addmm_out(out, b1, x, w1.t());
  else
    at::mm_out(out, x, w1.t());
  out.relu_();
}

struct FeedForwardFunction : public torch::autograd::Function<FeedForwardFunction> {
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& x, const torch::Tensor& w1,
                               const torch::Tensor& b1, const torch::Tensor& w2, const torch::Tensor& b2) {
    ctx->save_for_backward({x, w1, b1, w2, b2});
    const int64_t rows = x.size(0), hidden = w1.size(0), out = w2.size(0);
    auto y = torch::empty({rows, out}, x.options());
    auto h = torch::empty({std::min(rows, kRowsPerBlock), hidden}, x.options());
    for (int64_t r = 0; r < rows; r += kRowsPerBlock) {
      const int64_t n = std::min(kRowsPerBlock, rows - r);
      auto hb = h.narrow(0, 0, n);
      hidden_block(x.narrow(0, r, n), w1, b1, hb);
      auto yb = y.narrow(0, r, n);
      if (b2.defined())
        at::addmm_out(yb, b2, hb, w2.t());
      else
        at::mm_out(yb, hb, w2.t());
    }
    return y;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad_outputs) {
    auto saved = ctx->get_saved_variables();
    const auto &x = saved[0], &w1 = saved[1], &b1 = saved[2], &w2 = saved[3], &b2 = saved[4];
    auto gy = grad_outputs[0].contiguous();
    const int64_t rows = x.size(0), hidden = w1.size(0);
    auto gx = torch::empty_like(x);
    auto gw1 = torch::zeros_like(w1), gw2 = torch::zeros_like(w2);
    auto gb1 = b1.defined() ? torch::zeros_like(b1) : torch::Tensor();
    auto gb2 = b2.defined() ? gy.sum(0) : torch::Tensor();
    auto h = torch::empty({std::min(rows, kRowsPerBlock), hidden}, x.options());
    auto gh = torch::empty_like(h);
    for (int64_t r = 0; r < rows; r += kRowsPerBlock) {
      const int64_t n = std::min(kRowsPerBlock, rows - r);
      auto xb = x.narrow(0, r, n), gyb = gy.narrow(0, r, n);
      auto hb = h.narrow(0, 0, n), ghb = gh.narrow(0, 0, n);
      hidden_block(xb, w1, b1, hb);
      gw2.addmm_(gyb.t(), hb);
      at::mm_out(ghb, gyb, w2);
      ghb.masked_fill_(hb <= 0, 0);  // the ReLU's gradient (zero at 0, as torch::relu's)
      gw1.addmm_(ghb.t(), xb);
      if (gb1.defined()) gb1.add_(ghb.sum(0));
      auto gxb = gx.narrow(0, r, n);
      at::mm_out(gxb, ghb, w1);
    }
    return {gx, gw1, gb1, gw2, gb2};
  }
};

}  // namespace

namespace {

std::atomic<bool>& reference_ops_flag() {
  static std::atomic<bool> on{[] {
    const char* v = std::getenv("TAPTR_REFERENCE_TRAINING_OPS");
    return v && std::strcmp(v, "1") == 0;
  }()};
  return on;
}

}  // namespace

bool reference_training_ops() { return reference_ops_flag().load(); }

void set_reference_training_ops(bool on) { reference_ops_flag().store(on); }

torch::Tensor feed_forward_rows(const torch::Tensor& x, const torch::nn::Linear& linear1,
                                const torch::nn::Linear& linear2) {
  const auto& w1 = linear1->weight;
  const auto& w2 = linear2->weight;
  if (!x.device().is_cpu() || x.scalar_type() != torch::kFloat32 || w1.scalar_type() != torch::kFloat32 ||
      w2.scalar_type() != torch::kFloat32)
    throw Error("feed_forward_rows runs on float32 CPU tensors only");
  if (x.size(-1) != w1.size(1) || w2.size(1) != w1.size(0))
    throw Error("feed_forward_rows: the layers do not match the input");
  std::vector<int64_t> shape(x.sizes().begin(), x.sizes().end());
  shape.back() = w2.size(0);
  auto rows = x.reshape({-1, x.size(-1)}).contiguous();
  return FeedForwardFunction::apply(rows, w1.contiguous(), linear1->bias, w2.contiguous(), linear2->bias).view(shape);
}

}  // namespace taptr
