/* Drawing of tracked points for taptroverlay: point markers, fading trails
 * and the edit-mode fill of a point triangulation, on packed 8-bit RGB-family
 * frames in place. No GStreamer here: the element hands over the frame
 * memory, its channel layout and the points in frame pixels. */
#pragma once

#include <array>
#include <cstdint>
#include <deque>
#include <unordered_map>
#include <vector>

#include <opencv2/core.hpp>

namespace taptr_overlay {

/* Where R, G, B and alpha sit in a pixel (byte offsets); alpha < 0 for
 * formats without one (x padding is left untouched). */
struct Layout {
  int r = 0, g = 1, b = 2, a = -1;
  int pixel_stride = 3;
};

/* A point of one frame, in pixels of the frame being drawn. */
struct Point {
  unsigned id = 0;
  float x = 0, y = 0;
  bool visible = false;
  bool tracking = false;
};

enum class Mode { Points, Edit };

struct Settings {
  Mode mode = Mode::Points;
  unsigned trail_length = 16;  // frames
  int point_radius = 4;        // px
  int line_width = 2;          // px
  bool show_occluded = true;
  uint32_t fill_argb = 0x80ff0000u;
  uint32_t fill_end_argb = 0x800000ffu;
  unsigned fill_period = 0;  // frames, 0 = constant fill_argb
};

/* A frame to draw on: packed pixels, rows of `stride` bytes. */
struct Frame {
  uint8_t* data = nullptr;
  int width = 0, height = 0;
  int stride = 0;
  Layout layout;
};

struct Rgb {
  uint8_t r = 0, g = 0, b = 0;
};

/* The rainbow colour of a vertical position v in [0, 1] (clamped): hue 0
 * (red, top) to 288 degrees (magenta, bottom), full saturation and value. */
Rgb rainbow(double v);

/* Colour of the edit fill on a frame: fill_argb, or, with a period, a
 * back-and-forth linear blend fill -> fill_end -> fill over fill_period
 * frames. */
uint32_t fill_color_at(const Settings& s, uint64_t frame_index);

/* Per-stream drawing state: point colours, trails, the edit triangulation. */
class Renderer {
 public:
  /* Forget trails, colours and the triangulation (new stream or geometry). */
  void reset();

  /* Image for the edit fill (8-bit BGRA, as decoded by OpenCV plus an alpha
   * channel); an empty Mat means a colour fill. */
  void set_texture(const cv::Mat& bgra) { texture_ = bgra; }
  bool has_texture() const { return !texture_.empty(); }

  void render(const Frame& frame, const std::vector<Point>& points, uint64_t frame_index, const Settings& s);

  /* Triangles of the edit mode, as point ids (for tests and debugging). */
  const std::vector<std::array<unsigned, 3>>& triangles() const { return triangles_; }
  bool triangulated() const { return triangulated_; }

 private:
  struct TrailPoint {
    float x, y;
    bool visible;
  };

  void update_colours_and_trails(const std::vector<Point>& points, const Frame& frame, unsigned trail_length);
  void draw_points(const Frame& frame, const std::vector<Point>& points, const Settings& s);
  void triangulate(const std::vector<Point>& points, const Frame& frame);
  void draw_edit(const Frame& frame, const std::vector<Point>& points, uint64_t frame_index, const Settings& s);

  std::unordered_map<unsigned, Rgb> colours_;
  std::unordered_map<unsigned, std::deque<TrailPoint>> trails_;

  bool triangulated_ = false;
  std::vector<std::array<unsigned, 3>> triangles_;
  std::vector<std::array<cv::Point2f, 3>> tex_coords_;  // positions on the triangulation frame
  cv::Size tex_frame_size_;
  cv::Mat texture_;
};

}  // namespace taptr_overlay
