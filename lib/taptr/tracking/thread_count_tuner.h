// Automatic CPU thread count for a stream: all cores, or one core while the
// others are busy. With two spinning OpenMP threads and one core held by
// another process, every parallel operation waits a scheduler time slice for
// the descheduled thread, and the stream runs at about half its one-thread
// rate (docs/performance.md). The tuner measures instead of guessing: it
// runs at one count, tries the other for a short trial now and then, and
// keeps whichever was faster.
#pragma once

#include <functional>
#include <vector>

namespace taptr {

class ThreadCountTuner {
 public:
  // max_threads: the "all cores" count (<= 0: the machine's cores).
  // frames_per_cycle: frames timed together, the tracker's stride (one
  // window decode in each). trial_every: cycles between trials.
  // apply: sets the count on the calling thread (default
  // taptr::set_cpu_threads); the tracker's thread must be the caller.
  ThreadCountTuner(int max_threads, int frames_per_cycle, int trial_every = 64,
                   std::function<void(int)> apply = nullptr);

  // Before a frame's work: applies the count chosen for it.
  void before_frame();
  // After it: the seconds it took.
  void after_frame(double seconds);

  int threads() const { return trial_ ? other() : current_; }
  int max_threads() const { return max_threads_; }
  int switches() const { return switches_; }
  int trials() const { return trials_; }

 private:
  int other() const { return current_ == 1 ? max_threads_ : 1; }
  void end_cycle(double seconds);
  double steady_median() const;

  int max_threads_, frames_per_cycle_, trial_every_;
  std::function<void(int)> apply_;
  int applied_ = 0;
  int current_;
  bool trial_ = false;
  int frame_in_cycle_ = 0;
  double cycle_s_ = 0;
  int warmup_cycles_ = 2;
  int cycles_to_trial_;
  std::vector<double> steady_;  // the last cycles at current_, oldest first
  std::vector<double> trial_cycles_;
  int switches_ = 0, trials_ = 0;
};

}  // namespace taptr
