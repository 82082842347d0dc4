// Sizes of the multi-scale feature maps of one frame, flattened row-major
// and concatenated from the finest level to the coarsest.
#pragma once

#include <cstdint>
#include <vector>

namespace taptr {

struct FeatureLevels {
  std::vector<int64_t> heights, widths, starts;
  int64_t tokens = 0;

  void add(int64_t h, int64_t w) {
    heights.push_back(h);
    widths.push_back(w);
    starts.push_back(tokens);
    tokens += h * w;
  }
  int64_t count() const { return static_cast<int64_t>(heights.size()); }
  int64_t size(int64_t l) const { return heights[l] * widths[l]; }
  bool operator==(const FeatureLevels& o) const { return heights == o.heights && widths == o.widths; }
};

}  // namespace taptr
