#include "taptr/model/position_encoding.h"

#include <cmath>

namespace taptr {

torch::Tensor sine_encode(const torch::Tensor& values, int64_t num_freqs, double temperature) {
  auto opts = values.options();
  auto k = torch::arange(num_freqs, opts);
  auto dim_t = torch::pow(temperature, 2 * torch::floor(k / 2) / static_cast<double>(num_freqs));
  auto scaled = values.unsqueeze(-1) / dim_t;
  auto even = (torch::remainder(torch::arange(num_freqs, opts.dtype(torch::kLong)), 2) == 0);
  return torch::where(even, scaled.sin(), scaled.cos());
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
  const double two_pi = 2 * M_PI;
  auto scaled = boxes * two_pi;
  auto parts = scaled.unbind(-1);  // x, y, w, h
  return torch::cat({sine_encode(parts[1], 128, temperature), sine_encode(parts[0], 128, temperature),
                     sine_encode(parts[2], 128, temperature), sine_encode(parts[3], 128, temperature)},
                    -1);
}

}  // namespace taptr
