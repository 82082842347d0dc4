// libFuzzer harness of the point selection formats of the taptr element
// (gst-taptr/point_selection.cpp, numbers through GLib's g_ascii_strtod):
// the same input bytes go to read_query_file (as the file), parse_points and
// parse_region (as the property text); an accepted region is then clipped
// to a frame and laid out as a grid, as the element does.
//
// A std::invalid_argument is a correct rejection (for read_query_file its
// message names the file); any other exception, a crash, a sanitizer
// report, a hang or runaway memory is a bug, and so is an accepted point or
// region that breaks the documented guarantees.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <exception>
#include <stdexcept>
#include <string>
#include <vector>

#include "../gst-taptr/point_selection.h"
#include "fuzz_common.h"

namespace {

void check_points(const std::vector<gsttaptr::QueryPoint>& points, const char* what) {
  for (const auto& p : points) {
    fuzz::check(p.frame >= 0 && p.frame <= INT32_MAX, std::string(what) + ": frame out of range");
    fuzz::check(std::isfinite(p.x) && std::isfinite(p.y) && p.x >= 0 && p.y >= 0,
                std::string(what) + ": coordinate not finite and >= 0");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static fuzz::InputFile input;
  const std::string& path = input.write(data, size);
  const std::string text(reinterpret_cast<const char*>(data), size);

  try {
    check_points(gsttaptr::read_query_file(path), "read_query_file");
  } catch (const std::invalid_argument& e) {
    fuzz::check(std::strstr(e.what(), path.c_str()) != nullptr,
                std::string("query file error does not name the file: ") + e.what());
  } catch (const std::exception& e) {
    fuzz::die(std::string("read_query_file threw an exception other than std::invalid_argument: ") + e.what());
  }

  try {
    check_points(gsttaptr::parse_points(text), "parse_points");
  } catch (const std::invalid_argument&) {
  } catch (const std::exception& e) {
    fuzz::die(std::string("parse_points threw an exception other than std::invalid_argument: ") + e.what());
  }

  gsttaptr::Region region;
  bool have_region = false;
  try {
    have_region = gsttaptr::parse_region(text, &region);
  } catch (const std::invalid_argument&) {
  } catch (const std::exception& e) {
    fuzz::die(std::string("parse_region threw an exception other than std::invalid_argument: ") + e.what());
  }
  if (have_region) {
    fuzz::check(std::isfinite(region.x) && std::isfinite(region.y) && std::isfinite(region.w) &&
                    std::isfinite(region.h) && region.x >= 0 && region.y >= 0 && region.w > 0 && region.h > 0,
                "accepted region is not finite with x, y >= 0 and w, h > 0");
    const int width = 640, height = 480;
    gsttaptr::Region clipped;
    if (gsttaptr::clip_region(region, width, height, &clipped)) {
      fuzz::check(clipped.x >= 0 && clipped.y >= 0 && clipped.w >= 1 && clipped.h >= 1 &&
                      clipped.x + clipped.w <= width && clipped.y + clipped.h <= height,
                  "clipped region is not inside the frame");
      const int n = 1 + static_cast<int>(size % 7);
      const auto grid = gsttaptr::grid_points(n, clipped);
      fuzz::check(grid.size() == static_cast<size_t>(n) * n, "grid has the wrong number of points");
      // On pixels of the region: [x, x + w - 1], or x itself where x + w - 1
      // rounds below x (w == 1).
      const double x_last = std::max(clipped.x, clipped.x + clipped.w - 1);
      const double y_last = std::max(clipped.y, clipped.y + clipped.h - 1);
      for (const auto& p : grid)
        fuzz::check(p.frame == 0 && p.x >= clipped.x && p.x <= x_last && p.y >= clipped.y && p.y <= y_last,
                    "grid point outside the clipped region");
    }
  }
  return 0;
}
