// CPU inference kernel of the sine encodings (position_encoding.h): the
// division by the channel's frequency, the phase and the sine in one pass.
// The decoder encodes every query box of a window in each layer, about a
// million sines per layer for 256 points; LibTorch's three element-wise
// passes (divide, add, sin) cost about 5 % of a streamed frame.
#pragma once

#include <torch/torch.h>

namespace taptr {

// out[..., k] = sin(values[...] / dim_t[k] + phase[k]); values float32 (any
// shape), dim_t and phase float32 [F]. The quotient and sum round as in
// LibTorch; the sine is within a few units in the last place of the exact
// value for arguments of magnitude up to about 2000 (the encodings' are
// below 8).
torch::Tensor sine_encode_cpu(const torch::Tensor& values, const torch::Tensor& dim_t, const torch::Tensor& phase);

// The sine of sine_encode_cpu for one float, exposed for its test.
float sine_for_encoding(float x);

}  // namespace taptr
