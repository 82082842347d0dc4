// The sliding-window schedule: windows of S frames every `stride` frames;
// a window that would pass the end is shifted back to end at the last frame.
#pragma once

#include <cstdint>
#include <vector>

namespace taptr {

struct Window {
  int64_t id;    // position in the schedule (the long-video rule uses it)
  int64_t head;  // first frame
  int64_t tail;  // last frame (head + S - 1)
};

// Requires num_frames >= window_size.
std::vector<Window> window_schedule(int64_t num_frames, int64_t window_size, int64_t stride);

// Content copy-forward gap of the official long-video rule: T // 24 for
// T > 24 (copy the content forward only after windows with id % gap == 0), else 1.
int64_t content_padding_gap(int64_t num_frames);

}  // namespace taptr
