// Receives named intermediate tensors (names as in the reference fixtures,
// e.g. "debug.memory.l0") so tests can say which block differs.
#pragma once

#include <torch/torch.h>

#include <functional>
#include <string>

namespace taptr {

using DebugSink = std::function<void(const std::string& name, const torch::Tensor& value)>;

}  // namespace taptr
