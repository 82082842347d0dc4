// CPU kernel of scaled dot-product attention over short sequences
// (inference): the decoder's temporal attention, where the sequence is the
// 8 frames of a window and the batch is the points. Tensor ops would run it
// as thousands of tiny products; here each (point, head, frame) row is one
// small loop.
#pragma once

#include <torch/torch.h>

namespace taptr {

// Sequences up to this length take the kernel.
constexpr int64_t kShortAttentionMaxLength = 16;

// q (already scaled), k, v: [L, B, H*D] float32 CPU (any strides);
// forbidden: bool [B, L, L] (true = not allowed) or
// undefined. Returns softmax(q k^T) v as [L, B, H*D] (contiguous).
torch::Tensor short_attention_cpu(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                                  int64_t heads, const torch::Tensor& forbidden);

}  // namespace taptr
