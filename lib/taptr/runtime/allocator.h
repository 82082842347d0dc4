// Memory allocator settings for inference.
#pragma once

namespace taptr {

// Lets glibc's malloc keep large freed blocks for reuse instead of
// returning them to the system at once. Inference allocates and frees
// tensors of tens to hundreds of MB for every window (attention scores, the
// cost volume); by default each becomes a fresh mapping whose pages fault
// in again, which with many points cost more than the arithmetic (see the
// 1024-point rows of docs/performance.md). Process-wide;
// a host application may prefer to leave it off. Returns false when the C
// library refused a setting.
bool reuse_large_allocations();

}  // namespace taptr
