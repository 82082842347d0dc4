// Times the phases of a pass (backbone, encoder, windows, ...) for profiles.
#pragma once

#include <torch/cuda.h>

#include <chrono>

namespace taptr {

// clock(&total) adds the time since the previous call (or since construction)
// to total; clock(nullptr) only restarts the lap. On CUDA it first waits for
// the queued kernels, so that each phase is charged with its own work. A
// disabled clock does nothing (no synchronisation either).
class PhaseClock {
 public:
  PhaseClock(bool enabled, bool cuda) : enabled_(enabled), cuda_(cuda), start_(Clock::now()) {}

  void operator()(double* total) {
    if (!enabled_) return;
    if (cuda_) torch::cuda::synchronize();
    const auto now = Clock::now();
    if (total) *total += std::chrono::duration<double>(now - start_).count();
    start_ = now;
  }

 private:
  using Clock = std::chrono::steady_clock;
  bool enabled_, cuda_;
  Clock::time_point start_;
};

}  // namespace taptr
