// Preloaded for memcheck runs only. Debian's LibTorch pulls in OpenCV, whose
// JPEG XL codec loads libhwy; libhwy measures its timer with rdtscp when it
// is loaded, an instruction valgrind 3.19 does not emulate (SIGILL). This
// stands in for that one function.
#include <cstdint>

namespace hwy {
namespace platform {
uint64_t TimerResolution() { return 1; }
}  // namespace platform
}  // namespace hwy
