#include "taptr/runtime/training_kernels.h"

#include <atomic>

namespace taptr {

namespace {
std::atomic<bool> g_training_kernels{true};
}  // namespace

bool training_kernels() { return g_training_kernels.load(std::memory_order_relaxed); }

void set_training_kernels(bool on) { g_training_kernels.store(on, std::memory_order_relaxed); }

}  // namespace taptr
