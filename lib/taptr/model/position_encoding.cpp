#include "taptr/model/position_encoding.h"

#include <cmath>

#include "taptr/model/kernels/cpu_inference.h"
#include "taptr/model/kernels/sine_encode_cpu.h"

namespace taptr {

torch::Tensor sine_encode(const torch::Tensor& values, int64_t num_freqs, double temperature) {
  // Channel k has the frequency temperature^(2 floor(k/2) / num_freqs), sin on
  // even k, cos on odd k; cos(x) is taken as sin(x + pi/2), so one sin over
  // all channels, with no interleaving copy (it agrees to float rounding).
  auto opts = values.options();
  auto k = torch::arange(num_freqs, opts);
  auto dim_t = torch::pow(temperature, 2 * torch::floor(k / 2) / static_cast<double>(num_freqs));
  auto phase = torch::remainder(k, 2) * (M_PI / 2);
  if (cpu_float_inference(values, values)) return sine_encode_cpu(values, dim_t, phase);
  return torch::sin(values.unsqueeze(-1) / dim_t + phase);
}

torch::Tensor sine_position_map(int64_t channels, int64_t height, int64_t width, double temperature_h,
                                double temperature_w, const torch::TensorOptions& options) {
  const double two_pi = 2 * M_PI;
  const double eps = 1e-6;
  const int64_t half = channels / 2;
  auto y = torch::arange(1, height + 1, options) / (static_cast<float>(height) + eps) * two_pi;
  auto x = torch::arange(1, width + 1, options) / (static_cast<float>(width) + eps) * two_pi;
  auto pos_y = sine_encode(y, half, temperature_h);  // [H, half]
  auto pos_x = sine_encode(x, half, temperature_w);  // [W, half]
  auto py = pos_y.t().unsqueeze(2).expand({half, height, width});
  auto px = pos_x.t().unsqueeze(1).expand({half, height, width});
  return torch::cat({py, px}, 0).contiguous();
}

torch::Tensor sine_box_embedding(const torch::Tensor& boxes, double temperature) {
  // Parts in the order y, x, w, h, each 128 channels.
  auto order = torch::tensor({1, 0, 2, 3}, torch::TensorOptions().dtype(torch::kLong).device(boxes.device()));
  auto parts = boxes.index_select(-1, order) * (2 * M_PI);
  return sine_encode(parts, 128, temperature).flatten(-2);
}

}  // namespace taptr
