#include "taptr/tracking/thread_count_tuner.h"

#include <algorithm>
#include <thread>

#include "taptr/runtime/threads.h"

namespace taptr {

namespace {

constexpr size_t kSteadyCycles = 8;  // cycles the steady figure is the median of
constexpr int kTrialCycles = 2;
constexpr int kFirstTrialAfter = 4;  // cycles: decide early, then every trial_every
constexpr double kSwitchGain = 0.9;  // the other count must be 10 % faster

}  // namespace

ThreadCountTuner::ThreadCountTuner(int max_threads, int frames_per_cycle, int trial_every,
                                   std::function<void(int)> apply)
    : max_threads_(max_threads > 0 ? max_threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()))),
      frames_per_cycle_(std::max(1, frames_per_cycle)),
      trial_every_(std::max(1, trial_every)),
      apply_(apply ? std::move(apply) : std::function<void(int)>(set_cpu_threads)),
      current_(max_threads_),
      cycles_to_trial_(kFirstTrialAfter) {}

void ThreadCountTuner::before_frame() {
  const int n = threads();
  if (n != applied_) {
    apply_(n);
    applied_ = n;
  }
}

void ThreadCountTuner::after_frame(double seconds) {
  cycle_s_ += seconds;
  if (++frame_in_cycle_ < frames_per_cycle_) return;
  const double s = cycle_s_;
  frame_in_cycle_ = 0;
  cycle_s_ = 0;
  end_cycle(s);
}

// Never empty when a trial ends: a trial starts only after a steady cycle,
// and a switch seeds the steady cycles with the trial's.
double ThreadCountTuner::steady_median() const {
  std::vector<double> v = steady_;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

void ThreadCountTuner::end_cycle(double seconds) {
  // The first windows run with empty or padded state and model warm-up.
  if (warmup_cycles_ > 0) {
    --warmup_cycles_;
    return;
  }
  if (max_threads_ == 1) return;
  if (trial_) {
    trial_cycles_.push_back(seconds);
    if (static_cast<int>(trial_cycles_.size()) < kTrialCycles) return;
    double trial_s = 0;
    for (double t : trial_cycles_) trial_s += t;
    trial_s /= static_cast<double>(trial_cycles_.size());
    ++trials_;
    trial_ = false;
    if (trial_s < kSwitchGain * steady_median()) {
      current_ = other();
      steady_ = trial_cycles_;
      ++switches_;
    }
    trial_cycles_.clear();
    cycles_to_trial_ = trial_every_;
    return;
  }
  steady_.push_back(seconds);
  if (steady_.size() > kSteadyCycles) steady_.erase(steady_.begin());
  if (--cycles_to_trial_ <= 0) trial_ = true;
}

}  // namespace taptr
