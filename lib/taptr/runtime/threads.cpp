#include "taptr/runtime/threads.h"

#include <dlfcn.h>

#include <ATen/Parallel.h>

#include <algorithm>
#include <atomic>
#include <thread>

#include <torch/torch.h>

namespace taptr {

void set_cpu_threads(int n) {
  if (n <= 0) n = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  torch::set_num_threads(n);
  using SetThreads = void (*)(int);
  if (auto set_blas = reinterpret_cast<SetThreads>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"))) set_blas(1);
}

int kernel_threads() {
  std::atomic<int> seen{1};
  at::parallel_for(0, 1024, 1, [&](int64_t, int64_t) {
    const int mine = at::get_thread_num() + 1;
    int cur = seen.load();
    while (mine > cur && !seen.compare_exchange_weak(cur, mine)) {
    }
  });
  return seen.load();
}

}  // namespace taptr
