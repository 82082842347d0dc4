// Sine positional encodings of the official code. Channel k of a scalar a
// with F frequencies is sin(a / t^(2*floor(k/2)/F)) for even k, cos(...) for odd k.
#pragma once

#include <torch/torch.h>

namespace taptr {

// Interleaved sin/cos of `values` (any shape) with `num_freqs` channels: [..., num_freqs].
torch::Tensor sine_encode(const torch::Tensor& values, int64_t num_freqs, double temperature);

// Feature-map encoding (PositionEmbeddingSineHW, no padding): [C, H, W] with
// channels [y (C/2), x (C/2)], positions (i+1)/(size+1e-6)*2pi.
torch::Tensor sine_position_map(int64_t channels, int64_t height, int64_t width, double temperature_h,
                                double temperature_w, const torch::TensorOptions& options);

// Query-box encoding (gen_sineembed_for_position): boxes [..., 4] (x, y, w, h)
// in [0,1] -> [..., 512] with 128 frequencies each, in the order y, x, w, h.
torch::Tensor sine_box_embedding(const torch::Tensor& boxes, double temperature);

}  // namespace taptr
