// Memory allocator settings for inference.
#pragma once

namespace taptr {

// Lets glibc's malloc keep large freed blocks for reuse instead of
// returning them to the system at once. Inference allocates and frees
// tensors of tens to hundreds of MB for every window (attention scores, the
// cost volume); by default each becomes a fresh mapping whose pages fault
// in again, which here cost more than the arithmetic (the cost-volume
// preparation at 1024 points: 1.4 s vs 0.36 s per window). Process-wide;
// a host application may prefer to leave it off. Returns false when the C
// library refused a setting.
bool reuse_large_allocations();

}  // namespace taptr
