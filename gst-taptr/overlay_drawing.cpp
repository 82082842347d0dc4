/* Drawing of tracked points for taptroverlay. Every primitive is drawn as an
 * 8-bit coverage mask (anti-aliased, sub-pixel positions) in a small region
 * of interest and then blended into the frame, so one code path serves every
 * channel order and any opacity. */
#include "overlay_drawing.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

namespace taptr_overlay {

namespace {

/* OpenCV draws with fixed-point coordinates: 4 fractional bits. */
constexpr int kShift = 4;
constexpr float kOne = 1 << kShift;

/* Coordinates beyond this are not drawn (and cannot overflow an int). */
constexpr float kFar = 1e6f;

bool drawable(float x, float y) {
  return std::isfinite(x) && std::isfinite(y) && std::fabs(x) < kFar && std::fabs(y) < kFar;
}

cv::Rect frame_rect(const Frame& f) { return cv::Rect(0, 0, f.width, f.height); }

cv::Point to_fixed(float x, float y, const cv::Point& origin) {
  return cv::Point(static_cast<int>(std::lround((x - origin.x) * kOne)),
                   static_cast<int>(std::lround((y - origin.y) * kOne)));
}

/* Bounding box of some points, grown by margin pixels. */
cv::Rect box_of(const cv::Point2f* p, int n, int margin) {
  float x0 = p[0].x, x1 = p[0].x, y0 = p[0].y, y1 = p[0].y;
  for (int i = 1; i < n; i++) {
    x0 = std::min(x0, p[i].x);
    x1 = std::max(x1, p[i].x);
    y0 = std::min(y0, p[i].y);
    y1 = std::max(y1, p[i].y);
  }
  const int ix0 = static_cast<int>(std::floor(x0)) - margin, iy0 = static_cast<int>(std::floor(y0)) - margin;
  const int ix1 = static_cast<int>(std::ceil(x1)) + margin, iy1 = static_cast<int>(std::ceil(y1)) + margin;
  return cv::Rect(ix0, iy0, ix1 - ix0 + 1, iy1 - iy0 + 1);
}

inline uint8_t mix(int dst, int src, int w256) {
  return static_cast<uint8_t>((src * w256 + dst * (256 - w256) + 128) >> 8);
}

/* Blends colour c at opacity alpha into f through mask (placed at roi). */
void paint_mask(const Frame& f, const cv::Rect& roi, const cv::Mat& mask, Rgb c, double alpha) {
  const int a256 = static_cast<int>(std::lround(std::clamp(alpha, 0.0, 1.0) * 256));
  if (a256 == 0) return;
  const Layout& l = f.layout;
  for (int y = 0; y < roi.height; y++) {
    const uint8_t* m = mask.ptr<uint8_t>(y);
    uint8_t* px = f.data + static_cast<size_t>(roi.y + y) * f.stride + static_cast<size_t>(roi.x) * l.pixel_stride;
    for (int x = 0; x < roi.width; x++, px += l.pixel_stride) {
      if (!m[x]) continue;
      const int w = (a256 * m[x] + 127) / 255;
      px[l.r] = mix(px[l.r], c.r, w);
      px[l.g] = mix(px[l.g], c.g, w);
      px[l.b] = mix(px[l.b], c.b, w);
      if (l.a >= 0) px[l.a] = mix(px[l.a], 255, w);
    }
  }
}

/* Blends a BGRA patch (its own alpha times the mask) into f at roi. */
void paint_patch(const Frame& f, const cv::Rect& roi, const cv::Mat& patch, const cv::Mat& mask) {
  const Layout& l = f.layout;
  for (int y = 0; y < roi.height; y++) {
    const uint8_t* m = mask.ptr<uint8_t>(y);
    const cv::Vec4b* s = patch.ptr<cv::Vec4b>(y);
    uint8_t* px = f.data + static_cast<size_t>(roi.y + y) * f.stride + static_cast<size_t>(roi.x) * l.pixel_stride;
    for (int x = 0; x < roi.width; x++, px += l.pixel_stride) {
      if (!m[x] || !s[x][3]) continue;
      const int w = (256 * m[x] * s[x][3] + 255 * 255 / 2) / (255 * 255);
      px[l.r] = mix(px[l.r], s[x][2], w);
      px[l.g] = mix(px[l.g], s[x][1], w);
      px[l.b] = mix(px[l.b], s[x][0], w);
      if (l.a >= 0) px[l.a] = mix(px[l.a], 255, w);
    }
  }
}

/* A disc (thickness < 0) or a ring of the given line thickness. */
void draw_circle(const Frame& f, float x, float y, int radius, int thickness, Rgb c, double alpha) {
  if (!drawable(x, y)) return;
  const cv::Point2f centre(x, y);
  const cv::Rect roi = box_of(&centre, 1, radius + std::max(thickness, 0) + 2) & frame_rect(f);
  if (roi.empty()) return;
  cv::Mat mask = cv::Mat::zeros(roi.size(), CV_8U);
  cv::circle(mask, to_fixed(x, y, roi.tl()), radius << kShift, cv::Scalar(255), thickness < 0 ? cv::FILLED : thickness,
             cv::LINE_AA, kShift);
  paint_mask(f, roi, mask, c, alpha);
}

void draw_line(const Frame& f, const cv::Point2f& p0, const cv::Point2f& p1, int thickness, Rgb c, double alpha) {
  if (!drawable(p0.x, p0.y) || !drawable(p1.x, p1.y)) return;
  const cv::Point2f ends[2] = {p0, p1};
  const cv::Rect roi = box_of(ends, 2, thickness + 2) & frame_rect(f);
  if (roi.empty()) return;
  cv::Mat mask = cv::Mat::zeros(roi.size(), CV_8U);
  cv::line(mask, to_fixed(p0.x, p0.y, roi.tl()), to_fixed(p1.x, p1.y, roi.tl()), cv::Scalar(255), thickness,
           cv::LINE_AA, kShift);
  paint_mask(f, roi, mask, c, alpha);
}

/* Filled triangle mask (no anti-aliasing, so that neighbouring triangles
 * neither overlap twice nor leave seams) at roi. */
void fill_triangle(cv::Mat& mask, const cv::Rect& roi, const std::array<cv::Point2f, 3>& t) {
  cv::Point pts[3];
  for (int i = 0; i < 3; i++) pts[i] = to_fixed(t[i].x, t[i].y, roi.tl());
  cv::fillConvexPoly(mask, pts, 3, cv::Scalar(255), cv::LINE_8, kShift);
}

double area2(const std::array<cv::Point2f, 3>& t) {
  return std::fabs((t[1].x - t[0].x) * (t[2].y - t[0].y) - (t[2].x - t[0].x) * (t[1].y - t[0].y));
}

Rgb rgb_of(uint32_t argb) {
  Rgb c;
  c.r = (argb >> 16) & 0xff;
  c.g = (argb >> 8) & 0xff;
  c.b = argb & 0xff;
  return c;
}

}  // namespace

Rgb rainbow(double v) {
  if (!std::isfinite(v)) v = 0;
  v = std::clamp(v, 0.0, 1.0);
  const double h = v * 288.0 / 60.0;  // sector 0..4.8
  const int sector = static_cast<int>(h);
  const double frac = h - sector;
  const uint8_t up = static_cast<uint8_t>(std::lround(255 * frac));
  const uint8_t down = static_cast<uint8_t>(255 - up);
  Rgb c;
  switch (sector) {
    case 0: c = {255, up, 0}; break;
    case 1: c = {down, 255, 0}; break;
    case 2: c = {0, 255, up}; break;
    case 3: c = {0, down, 255}; break;
    default: c = {up, 0, 255}; break;
  }
  return c;
}

uint32_t fill_color_at(const Settings& s, uint64_t frame_index) {
  if (s.fill_period == 0) return s.fill_argb;
  const double phase = static_cast<double>(frame_index % s.fill_period) / s.fill_period;
  const double w = 1.0 - std::fabs(2.0 * phase - 1.0);
  uint32_t out = 0;
  for (int shift = 0; shift < 32; shift += 8) {
    const double a = (s.fill_argb >> shift) & 0xff, b = (s.fill_end_argb >> shift) & 0xff;
    out |= static_cast<uint32_t>(std::lround(a + (b - a) * w)) << shift;
  }
  return out;
}

void Renderer::reset() {
  colours_.clear();
  trails_.clear();
  triangulated_ = false;
  triangles_.clear();
  tex_coords_.clear();
  tex_frame_size_ = cv::Size();
}

void Renderer::update_colours_and_trails(const std::vector<Point>& points, const Frame& frame,
                                         unsigned trail_length) {
  std::unordered_map<unsigned, std::deque<TrailPoint>> kept;
  for (const Point& p : points) {
    if (!p.tracking) continue;
    /* The colour is fixed where the point is first tracked: its query
     * position. */
    if (colours_.find(p.id) == colours_.end())
      colours_[p.id] = rainbow(frame.height > 1 ? p.y / (frame.height - 1) : 0.0);
    if (trail_length == 0) continue;
    auto it = trails_.find(p.id);
    std::deque<TrailPoint> trail = it != trails_.end() ? std::move(it->second) : std::deque<TrailPoint>();
    trail.push_back({p.x, p.y, p.visible});
    while (trail.size() > trail_length + 1) trail.pop_front();
    kept.emplace(p.id, std::move(trail));
  }
  /* Points not tracked on this frame lose their trail. */
  trails_ = std::move(kept);
}

void Renderer::draw_points(const Frame& frame, const std::vector<Point>& points, const Settings& s) {
  const int lw = std::max(1, s.line_width);
  if (s.trail_length > 0) {
    for (const auto& [id, trail] : trails_) {
      const Rgb c = colours_[id];
      const size_t n = trail.size();
      for (size_t k = 0; k + 1 < n; k++) {
        if (!s.show_occluded && !trail[k + 1].visible) continue;
        /* Age 0 is the newest segment: opaque; the oldest fades out. */
        const double age = static_cast<double>(n - 2 - k);
        const double alpha = 1.0 - age / s.trail_length;
        draw_line(frame, cv::Point2f(trail[k].x, trail[k].y), cv::Point2f(trail[k + 1].x, trail[k + 1].y), lw, c,
                  alpha);
      }
    }
  }
  for (const Point& p : points) {
    if (!p.tracking) continue;
    const Rgb c = colours_[p.id];
    if (p.visible)
      draw_circle(frame, p.x, p.y, s.point_radius, -1, c, 1.0);
    else if (s.show_occluded)
      draw_circle(frame, p.x, p.y, s.point_radius, lw, c, 1.0);
  }
}

void Renderer::triangulate(const std::vector<Point>& points, const Frame& frame) {
  std::vector<cv::Point2f> pos;
  std::vector<unsigned> ids;
  for (const Point& p : points) {
    if (!drawable(p.x, p.y)) continue;
    pos.emplace_back(p.x, p.y);
    ids.push_back(p.id);
  }
  if (pos.size() < 3) return;
  cv::Subdiv2D subdiv(box_of(pos.data(), static_cast<int>(pos.size()), 2));
  subdiv.insert(pos);
  std::vector<cv::Vec6f> list;
  subdiv.getTriangleList(list);

  /* Subdiv2D returns coordinates; its vertices are exactly the inserted
   * points, which identifies them (a duplicate position keeps the first id). */
  auto id_at = [&](float x, float y, unsigned* id, cv::Point2f* at) {
    for (size_t i = 0; i < pos.size(); i++)
      if (pos[i].x == x && pos[i].y == y) {
        *id = ids[i];
        *at = pos[i];
        return true;
      }
    return false;
  };
  triangles_.clear();
  tex_coords_.clear();
  for (const cv::Vec6f& t : list) {
    std::array<unsigned, 3> tri;
    std::array<cv::Point2f, 3> tex;
    bool ok = true;
    for (int i = 0; i < 3 && ok; i++) ok = id_at(t[2 * i], t[2 * i + 1], &tri[i], &tex[i]);
    if (!ok || tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] || area2(tex) < 1e-3) continue;
    triangles_.push_back(tri);
    tex_coords_.push_back(tex);
  }
  if (triangles_.empty()) return;
  triangulated_ = true;
  tex_frame_size_ = cv::Size(frame.width, frame.height);
}

void Renderer::draw_edit(const Frame& frame, const std::vector<Point>& points, uint64_t frame_index,
                         const Settings& s) {
  if (!triangulated_) {
    const bool all_tracked = points.size() >= 3 &&
                             std::all_of(points.begin(), points.end(), [](const Point& p) { return p.tracking; });
    if (all_tracked) triangulate(points, frame);
    if (!triangulated_) return;
  }

  std::unordered_map<unsigned, cv::Point2f> now;
  for (const Point& p : points)
    if (p.tracking && drawable(p.x, p.y)) now[p.id] = cv::Point2f(p.x, p.y);

  std::vector<size_t> live;
  std::vector<std::array<cv::Point2f, 3>> dst;
  for (size_t i = 0; i < triangles_.size(); i++) {
    std::array<cv::Point2f, 3> t;
    bool ok = true;
    for (int k = 0; k < 3 && ok; k++) {
      auto it = now.find(triangles_[i][k]);
      ok = it != now.end();
      if (ok) t[k] = it->second;
    }
    if (!ok) continue;
    live.push_back(i);
    dst.push_back(t);
  }
  if (dst.empty()) return;

  if (texture_.empty()) {
    /* One mask for all triangles, blended once. */
    std::vector<cv::Point2f> all;
    for (const auto& t : dst) all.insert(all.end(), t.begin(), t.end());
    const cv::Rect roi = box_of(all.data(), static_cast<int>(all.size()), 1) & frame_rect(frame);
    if (roi.empty()) return;
    cv::Mat mask = cv::Mat::zeros(roi.size(), CV_8U);
    for (const auto& t : dst) fill_triangle(mask, roi, t);
    const uint32_t argb = fill_color_at(s, frame_index);
    paint_mask(frame, roi, mask, rgb_of(argb), ((argb >> 24) & 0xff) / 255.0);
    return;
  }

  /* The image stands for the whole triangulation frame: a triangle takes
   * the part of the image it covered on that frame and follows its points. */
  const double sx = static_cast<double>(texture_.cols) / tex_frame_size_.width;
  const double sy = static_cast<double>(texture_.rows) / tex_frame_size_.height;
  for (size_t j = 0; j < dst.size(); j++) {
    const auto& t = dst[j];
    if (area2(t) < 1e-3) continue;
    const cv::Rect roi = box_of(t.data(), 3, 1) & frame_rect(frame);
    if (roi.empty()) continue;
    cv::Point2f src_tri[3], dst_tri[3];
    for (int k = 0; k < 3; k++) {
      const cv::Point2f& tc = tex_coords_[live[j]][k];
      src_tri[k] = cv::Point2f(static_cast<float>((tc.x + 0.5) * sx - 0.5), static_cast<float>((tc.y + 0.5) * sy - 0.5));
      dst_tri[k] = cv::Point2f(t[k].x - roi.x, t[k].y - roi.y);
    }
    const cv::Mat m = cv::getAffineTransform(src_tri, dst_tri);
    cv::Mat patch;
    cv::warpAffine(texture_, patch, m, roi.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    cv::Mat mask = cv::Mat::zeros(roi.size(), CV_8U);
    fill_triangle(mask, roi, t);
    paint_patch(frame, roi, patch, mask);
  }
}

void Renderer::render(const Frame& frame, const std::vector<Point>& points, uint64_t frame_index,
                      const Settings& s) {
  update_colours_and_trails(points, frame, s.mode == Mode::Points ? s.trail_length : 0);
  if (s.mode == Mode::Points)
    draw_points(frame, points, s);
  else
    draw_edit(frame, points, frame_index, s);
}

}  // namespace taptr_overlay
