/* Point selection for the taptr element: the text formats of its `points`,
 * `grid-region` and `query-file` properties, and the grid layout.
 *
 * Numbers are parsed with g_ascii_strtod (a '.' decimal separator whatever
 * the locale). Parse errors throw std::invalid_argument with a message that
 * names the offending item. */
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace gsttaptr {

struct QueryPoint {
  int64_t frame;  // frame of the stream the point is queried at
  double x, y;    // pixels of the first frame (pixel centres at integer coordinates)
};

/* "x,y;x,y;..." (queried at frame 0) or "t:x,y;..." for frame t; both may be
 * mixed. Spaces around items are allowed, a trailing ';' too; "" gives no
 * points. */
std::vector<QueryPoint> parse_points(const std::string& text);

struct Region {
  double x = 0, y = 0, w = 0, h = 0;  // pixels: left, top, width, height
};

/* "x,y,w,h" with w, h > 0 and x, y >= 0. "" means the whole frame and
 * returns false; a valid region returns true. */
bool parse_region(const std::string& text, Region* region);

/* A CSV file of "t,x,y" rows: t an integer frame >= 0, x and y pixels. An
 * optional header line (non-numeric first field), blank lines and lines
 * starting with '#' are skipped. Errors name the file and line. */
std::vector<QueryPoint> read_query_file(const std::string& path);

/* The region clipped to a width x height frame; false if nothing is left. */
bool clip_region(const Region& region, int width, int height, Region* clipped);

/* n x n points at the centres of the cells of an n x n grid over the
 * region, row by row (pixels of that frame). */
std::vector<QueryPoint> grid_points(int n, const Region& region);

}  // namespace gsttaptr
