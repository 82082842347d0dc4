#include "point_selection.h"

#include <glib.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <fstream>
#include <stdexcept>

namespace gsttaptr {

namespace {

std::string trim(const std::string& s) {
  const char* ws = " \t\r\n";
  const size_t b = s.find_first_not_of(ws);
  if (b == std::string::npos) return "";
  return s.substr(b, s.find_last_not_of(ws) - b + 1);
}

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> parts;
  size_t start = 0;
  for (;;) {
    const size_t end = s.find(sep, start);
    parts.push_back(s.substr(start, end == std::string::npos ? std::string::npos : end - start));
    if (end == std::string::npos) return parts;
    start = end + 1;
  }
}

// A finite number and nothing else (spaces around it allowed).
bool to_double(const std::string& text, double* value) {
  const std::string t = trim(text);
  if (t.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const double v = g_ascii_strtod(t.c_str(), &end);
  if (errno != 0 || end != t.c_str() + t.size() || !std::isfinite(v)) return false;
  *value = v;
  return true;
}

bool to_frame(const std::string& text, int64_t* value) {
  const std::string t = trim(text);
  if (t.empty() || t[0] == '-' || t[0] == '+') return false;
  char* end = nullptr;
  errno = 0;
  const guint64 v = g_ascii_strtoull(t.c_str(), &end, 10);
  if (errno != 0 || end != t.c_str() + t.size() || v > static_cast<guint64>(G_MAXINT32)) return false;
  *value = static_cast<int64_t>(v);
  return true;
}

}  // namespace

std::vector<QueryPoint> parse_points(const std::string& text) {
  std::vector<QueryPoint> points;
  const std::vector<std::string> items = split(text, ';');
  for (size_t i = 0; i < items.size(); ++i) {
    const std::string item = trim(items[i]);
    if (item.empty()) {
      if (i + 1 == items.size()) break;  // trailing ';' or empty text
      throw std::invalid_argument("empty point (two ';' in a row)");
    }
    QueryPoint p{0, 0, 0};
    std::string xy = item;
    const size_t colon = item.find(':');
    if (colon != std::string::npos) {
      if (!to_frame(item.substr(0, colon), &p.frame))
        throw std::invalid_argument("point \"" + item + "\": the frame before ':' must be an integer >= 0");
      xy = item.substr(colon + 1);
    }
    const std::vector<std::string> c = split(xy, ',');
    if (c.size() != 2 || !to_double(c[0], &p.x) || !to_double(c[1], &p.y))
      throw std::invalid_argument("point \"" + item + "\" is not \"x,y\" or \"t:x,y\" (numbers in pixels)");
    if (p.x < 0 || p.y < 0) throw std::invalid_argument("point \"" + item + "\" has a negative coordinate");
    points.push_back(p);
  }
  return points;
}

bool parse_region(const std::string& text, Region* region) {
  const std::string t = trim(text);
  if (t.empty()) return false;
  const std::vector<std::string> c = split(t, ',');
  Region r;
  if (c.size() != 4 || !to_double(c[0], &r.x) || !to_double(c[1], &r.y) || !to_double(c[2], &r.w) ||
      !to_double(c[3], &r.h))
    throw std::invalid_argument("region \"" + t + "\" is not \"x,y,w,h\" (numbers in pixels)");
  if (r.x < 0 || r.y < 0) throw std::invalid_argument("region \"" + t + "\": x and y must be >= 0");
  if (r.w <= 0 || r.h <= 0) throw std::invalid_argument("region \"" + t + "\": width and height must be > 0");
  *region = r;
  return true;
}

std::vector<QueryPoint> read_query_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument("cannot open query file \"" + path + "\"");
  std::vector<QueryPoint> points;
  std::string line;
  int64_t number = 0;
  bool first_content_line = true;
  while (std::getline(in, line)) {
    ++number;
    const std::string t = trim(line);
    if (t.empty() || t[0] == '#') continue;
    const std::vector<std::string> c = split(t, ',');
    QueryPoint p{0, 0, 0};
    double unused;
    if (first_content_line && !c.empty() && !to_double(c[0], &unused)) {
      first_content_line = false;  // a header
      continue;
    }
    first_content_line = false;
    if (c.size() != 3 || !to_frame(c[0], &p.frame) || !to_double(c[1], &p.x) || !to_double(c[2], &p.y))
      throw std::invalid_argument(path + ":" + std::to_string(number) + ": \"" + t +
                                  "\" is not \"t,x,y\" (frame >= 0, pixels)");
    if (p.x < 0 || p.y < 0)
      throw std::invalid_argument(path + ":" + std::to_string(number) + ": negative coordinate");
    points.push_back(p);
  }
  if (in.bad()) throw std::invalid_argument("error reading query file \"" + path + "\"");
  return points;
}

bool clip_region(const Region& region, int width, int height, Region* clipped) {
  const double x0 = std::max(region.x, 0.0), y0 = std::max(region.y, 0.0);
  const double x1 = std::min(region.x + region.w, static_cast<double>(width));
  const double y1 = std::min(region.y + region.h, static_cast<double>(height));
  if (x1 - x0 < 1 || y1 - y0 < 1) return false;
  *clipped = Region{x0, y0, x1 - x0, y1 - y0};
  return true;
}

std::vector<QueryPoint> grid_points(int n, const Region& region) {
  std::vector<QueryPoint> points;
  if (n <= 0) return points;
  // Pixel i covers [i - 0.5, i + 0.5]: cell centres of the region's extent,
  // kept on pixels of the region when the grid is finer than the pixels.
  auto centre = [n](double start, double size, int i) {
    const double c = start - 0.5 + (i + 0.5) * size / n;
    // start + size - 1 can round below start when size is 1 (0.2 + 1 - 1 is
    // 0.19999999999999996): keep the bounds ordered, as std::clamp requires,
    // so the point is the region's one pixel column (row) rather than
    // outside the region.
    return std::clamp(c, start, std::max(start, start + size - 1));
  };
  for (int r = 0; r < n; ++r)
    for (int c = 0; c < n; ++c) points.push_back({0, centre(region.x, region.w, c), centre(region.y, region.h, r)});
  return points;
}

}  // namespace gsttaptr
