// Which computations a training step's gradients go through on the CPU.
#pragma once

namespace taptr {

// True (the default): libtaptr's training kernels, each with its own
// backward pass (oneDNN's sgemm for the linear layers, the cost volume's
// local correlation, the matching loss's cross-entropy). False: LibTorch's operators through autograd, the
// reference the kernels are tested against (tests/test_training_kernels.cpp);
// both give the same gradients up to float rounding. Process-wide; set it
// before a step, not during one.
bool training_kernels();
void set_training_kernels(bool on);

}  // namespace taptr
