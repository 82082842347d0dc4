// CPU threads of libtaptr.
#pragma once

namespace taptr {

// Sets LibTorch's intra-op threads (n <= 0: all cores) and keeps OpenBLAS,
// when LibTorch uses it, single-threaded: OpenBLAS's own thread pool and
// LibTorch's OpenMP pool otherwise compete for the same cores after every
// parallel tensor operation, which makes small matrix products several
// times slower (compare `taptr-bench --model tiny-r18 --stream` with
// OPENBLAS_NUM_THREADS unset and = 1 before this call existed).
// Process-wide, as LibTorch's thread settings are.
void set_cpu_threads(int n);

// How many threads libtaptr's own CPU kernels (their at::parallel_for loops)
// run on at the current setting: LibTorch's thread count where libtaptr was
// compiled with OpenMP, 1 where it was not (the loop then stays on the
// calling thread whatever the setting).
int kernel_threads();

}  // namespace taptr
