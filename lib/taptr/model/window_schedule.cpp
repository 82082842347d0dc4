#include "taptr/model/window_schedule.h"

#include "taptr/runtime/error.h"

namespace taptr {

std::vector<Window> window_schedule(int64_t T, int64_t S, int64_t stride) {
  if (T < S) throw Error("window schedule needs at least " + std::to_string(S) + " frames, got " + std::to_string(T));
  int64_t count = (T - S) / stride + 1;
  if (S + stride * (count - 1) < T) ++count;
  std::vector<Window> out;
  for (int64_t w = 0; w < count; ++w) {
    int64_t head = stride * w;
    if (head + S > T) head = T - S;
    out.push_back({w, head, head + S - 1});
  }
  return out;
}

int64_t content_padding_gap(int64_t T) { return T > 24 ? T / 24 : 1; }

}  // namespace taptr
