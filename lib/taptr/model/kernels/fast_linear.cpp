#include "taptr/model/kernels/fast_linear.h"

#include <dlfcn.h>

#include <cstdlib>
#include <cstring>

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
