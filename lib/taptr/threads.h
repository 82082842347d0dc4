// CPU threads of libtaptr.
#pragma once

namespace taptr {

// Sets LibTorch's intra-op threads (n <= 0: all cores) and keeps OpenBLAS,
// when LibTorch uses it, single-threaded: OpenBLAS's own thread pool and
// LibTorch's OpenMP pool otherwise compete for the same cores after every
// parallel tensor operation, which makes small matrix products up to ten
// times slower (measured: a 5440x64 by 64x64 product, 4 ms vs 0.4 ms).
// Process-wide, as LibTorch's thread settings are.
void set_cpu_threads(int n);

}  // namespace taptr
