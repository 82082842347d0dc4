// CPU kernel of scaled dot-product attention over long sequences
// (inference): the decoder's spatial attention, where the sequence is the
// points of one frame. Per (frame, head) the scores of one query row are
// computed, exponentiated and applied to the values in one pass, so the
// [L, L] score matrix is never written out.
#pragma once

#include <torch/torch.h>

namespace taptr {

// Head widths the kernel takes (multiples of 8).
bool long_attention_supported(int64_t head_dim);

// q (already scaled), k, v: [L, B, H*D] float32 CPU (any strides);
// forbidden: bool [B, L, L] (true = not allowed) or undefined. Returns
// softmax(q k^T) v as [L, B, H*D] (contiguous); a fully forbidden row gives
// NaN, as softmax over -inf does.
torch::Tensor long_attention_cpu(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                                 int64_t heads, const torch::Tensor& forbidden);

}  // namespace taptr
