// The two-layer feed-forward block linear2(relu(linear1(x))) on CPU rows,
// differentiable, in blocks of rows. The encoder's FFN runs on every token
// of every frame of a training clip (48 frames at 256x256: 261,120 rows x
// 256 hidden channels, 268 MB per hidden tensor); autograd through tensor ops
// keeps four such tensors alive and streams them through memory several
// times, and the ReLU backward over them alone took a tenth of a training
// step. Here the hidden activations live one block at a time: the forward
// keeps only its input, the backward recomputes each block's hidden rows
// (one extra product of the first layer) while they are in cache. Same
// result up to the order of float sums.
#pragma once

#include <torch/torch.h>

namespace taptr {

// x [..., in] float32 CPU; linear1 [hidden, in] (+ bias), linear2 [out,
// hidden] (+ bias). Returns [..., out]. Differentiable in x and all four
// parameters.
torch::Tensor feed_forward_rows(const torch::Tensor& x, const torch::nn::Linear& linear1,
                                const torch::nn::Linear& linear2);

// True when training takes the plain tensor ops instead of the blocked CPU
// path above, to compare their speed and results: TAPTR_REFERENCE_TRAINING_OPS=1
// at start-up, or set_reference_training_ops (tests).
bool reference_training_ops();
void set_reference_training_ops(bool on);

}  // namespace taptr
