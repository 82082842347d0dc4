#include "taptr/model/kernels/fast_linear.h"

#include <dlfcn.h>
#include <torch/csrc/autograd/custom_function.h>

#include <cstdlib>
#include <cstring>

#include "taptr/runtime/error.h"
#include "taptr/runtime/training_kernels.h"

namespace taptr {

namespace {

// dnnl_sgemm of oneDNN's C API (row-major C = alpha * op(A) op(B) + beta * C;
// returns dnnl_status_t, 0 = success), declared here because LibTorch
// installs no oneDNN headers.
using Sgemm = int (*)(char transa, char transb, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                      int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc);

Sgemm onednn_sgemm() {
  static const Sgemm fn = [] {
    const char* env = std::getenv("TAPTR_ONEDNN_GEMM");
    if (env && std::strcmp(env, "0") == 0) return Sgemm(nullptr);
    // Found only where LibTorch links oneDNN as a shared library; builds that
    // link it statically hide the symbol and keep the paths below.
    return reinterpret_cast<Sgemm>(dlsym(RTLD_DEFAULT, "dnnl_sgemm"));
  }();
  return fn;
}

// y [rows, out] = bias in every row, or zeros: what the product accumulates onto.
torch::Tensor bias_rows(const torch::Tensor& bias, int64_t rows, int64_t out, const torch::TensorOptions& options) {
  if (!bias.defined()) return torch::zeros({rows, out}, options);
  auto y = torch::empty({rows, out}, options);
  auto b = bias.contiguous();
  const float* src = b.data_ptr<float>();
  float* dst = y.data_ptr<float>();
  // A broadcast copy through TensorIterator (bias.expand().contiguous()) cost
  // several percent of a streamed frame; whole-row copies are a fraction of it.
  at::parallel_for(0, rows, 256, [&](int64_t begin, int64_t end) {
    for (int64_t r = begin; r < end; ++r) std::memcpy(dst + r * out, src, out * sizeof(float));
  });
  return y;
}

// y = x W^T + b, relu'd if asked, with oneDNN's sgemm for the products of
// the backward pass too: LibTorch's autograd sends them to OpenBLAS, whose
// Haswell kernels on AVX-512 CPUs it does not know took about a third of a
// training step (docs/training.md#where-a-steps-time-goes).
struct OneDnnLinearFunction : public torch::autograd::Function<OneDnnLinearFunction> {
  // bias: [out], or an empty tensor for none (LibTorch 1.13's custom
  // functions take no undefined inputs).
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& x,
                               const torch::Tensor& weight, const torch::Tensor& bias_or_empty, bool relu) {
    const torch::Tensor bias = bias_or_empty.numel() > 0 ? bias_or_empty : torch::Tensor();
    const int64_t in = weight.size(1), out = weight.size(0), rows = x.numel() / in;
    auto a = x.reshape({rows, in}).contiguous();
    auto w = weight.contiguous();
    auto y = bias_rows(bias, rows, out, a.options());
    if (onednn_sgemm()('N', 'T', rows, out, in, 1.0f, a.data_ptr<float>(), in, w.data_ptr<float>(), in,
                       bias.defined() ? 1.0f : 0.0f, y.data_ptr<float>(), out) != 0)
      throw Error("linear layer: oneDNN's sgemm failed");
    if (relu) y.relu_();
    std::vector<int64_t> shape(x.sizes().begin(), x.sizes().end());
    shape.back() = out;
    auto result = y.view(shape);
    ctx->save_for_backward({a, w, relu ? result : torch::Tensor()});
    ctx->saved_data["relu"] = relu;
    ctx->saved_data["bias"] = bias.defined();
    return result;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad_outputs) {
    auto saved = ctx->get_saved_variables();
    const auto& a = saved[0];
    const auto& w = saved[1];
    const int64_t rows = a.size(0), in = a.size(1), out = w.size(0);
    auto g = grad_outputs[0].reshape({rows, out});
    if (ctx->saved_data["relu"].toBool()) g = torch::threshold_backward(g, saved[2].reshape({rows, out}), 0);
    g = g.contiguous();
    const auto sgemm = onednn_sgemm();
    torch::Tensor gx, gw, gb;
    if (ctx->needs_input_grad(0)) {  // [rows, out] x [out, in]
      gx = torch::empty({rows, in}, a.options());
      if (sgemm('N', 'N', rows, in, out, 1.0f, g.data_ptr<float>(), out, w.data_ptr<float>(), in, 0.0f,
                gx.data_ptr<float>(), in) != 0)
        throw Error("linear layer: oneDNN's sgemm failed");
    }
    if (ctx->needs_input_grad(1)) {  // [out, rows] x [rows, in]
      gw = torch::empty({out, in}, a.options());
      if (sgemm('T', 'N', out, in, rows, 1.0f, g.data_ptr<float>(), out, a.data_ptr<float>(), in, 0.0f,
                gw.data_ptr<float>(), in) != 0)
        throw Error("linear layer: oneDNN's sgemm failed");
    }
    if (ctx->saved_data["bias"].toBool() && ctx->needs_input_grad(2)) gb = g.sum(0);
    std::vector<int64_t> shape = grad_outputs[0].sizes().vec();
    shape.back() = in;
    return {gx.defined() ? gx.view(shape) : gx, gw, gb, torch::Tensor()};
  }
};

torch::Tensor linear_rows_impl(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                               bool relu) {
  const int64_t in = weight.size(1), out = weight.size(0);
  const int64_t rows = x.numel() / in;
  const bool grad = torch::GradMode::is_enabled() && (x.requires_grad() || weight.requires_grad());
  const bool cpu_float = x.device().is_cpu() && x.scalar_type() == torch::kFloat32 &&
                         weight.scalar_type() == torch::kFloat32 &&
                         (!bias.defined() || bias.scalar_type() == torch::kFloat32);
  std::vector<int64_t> shape(x.sizes().begin(), x.sizes().end());
  shape.back() = out;
  if (grad && cpu_float && rows > 0 && training_kernels() && onednn_sgemm())
    return OneDnnLinearFunction::apply(x, weight, bias.defined() ? bias : torch::empty({0}, x.options()), relu);
  if (!grad && cpu_float && rows > 0) {
    if (auto sgemm = onednn_sgemm()) {
      auto a = x.reshape({rows, in}).contiguous();
      auto w = weight.contiguous();
      auto y = bias_rows(bias, rows, out, a.options());
      // y[rows, out] = a[rows, in] w[out, in]^T + y
      if (sgemm('N', 'T', rows, out, in, 1.0f, a.data_ptr<float>(), in, w.data_ptr<float>(), in,
                bias.defined() ? 1.0f : 0.0f, y.data_ptr<float>(), out) == 0) {
        if (relu) y.relu_();  // in place: the product is fresh and nothing else holds it
        return y.view(shape);
      }
    }
  }
  if (relu) return torch::relu(linear_rows_impl(x, weight, bias, false));
  if (grad || !cpu_float || rows < 256) return torch::nn::functional::linear(x, weight, bias);
  auto flat = x.reshape({rows, in}).contiguous();
  // [rows, in] row-major is a [1, in, rows, 1] image in channels-last layout,
  // and a [out, in] weight is a channels-last [out, in, 1, 1] kernel.
  auto image = flat.as_strided({1, in, rows, 1}, {rows * in, 1, in, in});
  auto kernel = weight.view({out, in, 1, 1});
  auto y = torch::conv2d(image, kernel, bias).contiguous(at::MemoryFormat::ChannelsLast);
  return y.as_strided({rows, out}, {out, 1}).view(shape);
}

}  // namespace

std::string linear_rows_kernel() { return onednn_sgemm() ? "oneDNN sgemm" : "LibTorch"; }

torch::Tensor linear_rows(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias) {
  return linear_rows_impl(x, weight, bias, false);
}

torch::Tensor linear_relu_rows(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias) {
  return linear_rows_impl(x, weight, bias, true);
}

}  // namespace taptr
