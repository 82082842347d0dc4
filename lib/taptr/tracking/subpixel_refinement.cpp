#include "taptr/tracking/subpixel_refinement.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <iterator>
#include <string>
#include <utility>

#include "taptr/runtime/error.h"

namespace taptr {

struct SubpixelRefinement::Image {
  const float* data;
  int64_t h, w;

  // Bilinear, coordinates clamped to the image (its border repeats; NaN reads 0).
  float at(float x, float y) const {
    const float max_x = static_cast<float>(w - 1), max_y = static_cast<float>(h - 1);
    x = x >= 0 ? (x <= max_x ? x : max_x) : 0.0f;
    y = y >= 0 ? (y <= max_y ? y : max_y) : 0.0f;
    const int64_t x0 = static_cast<int64_t>(x), y0 = static_cast<int64_t>(y);
    const int64_t x1 = std::min(x0 + 1, w - 1), y1 = std::min(y0 + 1, h - 1);
    const float fx = x - static_cast<float>(x0), fy = y - static_cast<float>(y0);
    const float* r0 = data + y0 * w;
    const float* r1 = data + y1 * w;
    const float top = r0[x0] + fx * (r0[x1] - r0[x0]);
    const float bottom = r1[x0] + fx * (r1[x1] - r1[x0]);
    return top + fy * (bottom - top);
  }
};

struct SubpixelRefinement::Alignment {
  float x, y, similarity;
};

namespace {

bool finite(float x, float y) { return std::isfinite(x) && std::isfinite(y); }

// Zero-mean normalised cross-correlation.
float similarity(const std::vector<float>& a, const std::vector<float>& b) {
  const size_t k = a.size();
  double ma = 0, mb = 0;
  for (size_t i = 0; i < k; ++i) {
    ma += a[i];
    mb += b[i];
  }
  ma /= static_cast<double>(k);
  mb /= static_cast<double>(k);
  double ab = 0, aa = 0, bb = 0;
  for (size_t i = 0; i < k; ++i) {
    const double da = a[i] - ma, db = b[i] - mb;
    ab += da * db;
    aa += da * da;
    bb += db * db;
  }
  return static_cast<float>(ab / std::sqrt(aa * bb + 1e-6));
}

}  // namespace

SubpixelRefinement::SubpixelRefinement(SubpixelRefinementOptions options) : options_(options) {
  if (options_.half_window < 1 || options_.half_window > 32)
    throw Error("sub-pixel refinement: half_window must be 1..32, got " + std::to_string(options_.half_window));
  if (options_.iterations < 1 || options_.iterations > 100)
    throw Error("sub-pixel refinement: iterations must be 1..100, got " + std::to_string(options_.iterations));
  if (!(options_.max_shift > 0) || !std::isfinite(options_.max_shift))
    throw Error("sub-pixel refinement: max_shift must be a positive number of pixels");
  if (!(options_.recovery_distance >= 0) || !std::isfinite(options_.recovery_distance))
    throw Error("sub-pixel refinement: recovery_distance must be a non-negative number of pixels");
  for (float v : {options_.hold_motion, options_.hold_frame_difference, options_.hold_anchor_difference})
    if (!(v >= 0) || !std::isfinite(v)) throw Error("sub-pixel refinement: the still hold's limits must be non-negative numbers");
  if (options_.hold_still_frames < 1) throw Error("sub-pixel refinement: hold_still_frames must be at least 1");
  if (!(options_.hold_stable_share >= 0 && options_.hold_stable_share <= 1))
    throw Error("sub-pixel refinement: hold_stable_share must be within [0, 1]");
  for (float v : {options_.min_similarity, options_.anchor_similarity, options_.recovery_margin})
    if (!(v >= -1 && v <= 1)) throw Error("sub-pixel refinement: similarities must be within [-1, 1]");
  const int64_t h = options_.half_window;
  for (int64_t dy = -h; dy <= h; ++dy)
    for (int64_t dx = -h; dx <= h; ++dx) {
      offsets_.push_back(static_cast<float>(dx));
      offsets_.push_back(static_cast<float>(dy));
    }
}

SubpixelRefinement::Patch SubpixelRefinement::cut_patch(const Image& im, float x, float y) const {
  Patch p;
  const size_t k = offsets_.size() / 2;
  p.value.resize(k);
  p.gx.resize(k);
  p.gy.resize(k);
  for (size_t i = 0; i < k; ++i) {
    const float px = x + offsets_[2 * i], py = y + offsets_[2 * i + 1];
    p.value[i] = im.at(px, py);
    p.gx[i] = 0.5f * (im.at(px + 1, py) - im.at(px - 1, py));
    p.gy[i] = 0.5f * (im.at(px, py + 1) - im.at(px, py - 1));
    p.hxx += static_cast<double>(p.gx[i]) * p.gx[i];
    p.hxy += static_cast<double>(p.gx[i]) * p.gy[i];
    p.hyy += static_cast<double>(p.gy[i]) * p.gy[i];
  }
  // Smallest eigenvalue of the normal matrix: a flat patch, or one with
  // gradient in one direction only (an edge), cannot fix a position.
  const double half_trace = 0.5 * (p.hxx + p.hyy);
  const double min_eigen = half_trace - std::sqrt(0.25 * (p.hxx - p.hyy) * (p.hxx - p.hyy) + p.hxy * p.hxy);
  const double side = 2.0 * static_cast<double>(options_.half_window);
  p.usable = finite(x, y) && std::isfinite(min_eigen) && min_eigen > 1e-3 * side * side;
  return p;
}

// Inverse-compositional Gauss-Newton on the translation, from (x0, y0).
SubpixelRefinement::Alignment SubpixelRefinement::align(const Image& im, const Patch& t, float x0, float y0) const {
  const size_t k = offsets_.size() / 2;
  const double det = t.hxx * t.hyy - t.hxy * t.hxy;
  double t_mean = 0;
  for (float v : t.value) t_mean += v;
  t_mean /= static_cast<double>(k);
  std::vector<float> cur(k);
  float x = x0, y = y0;
  for (int64_t it = 0; it < options_.iterations; ++it) {
    double i_mean = 0;
    for (size_t i = 0; i < k; ++i) {
      cur[i] = im.at(x + offsets_[2 * i], y + offsets_[2 * i + 1]);
      i_mean += cur[i];
    }
    i_mean /= static_cast<double>(k);
    double bx = 0, by = 0;
    for (size_t i = 0; i < k; ++i) {
      const double e = (t.value[i] - t_mean) - (cur[i] - i_mean);
      bx += t.gx[i] * e;
      by += t.gy[i] * e;
    }
    x += static_cast<float>((t.hyy * bx - t.hxy * by) / det);
    y += static_cast<float>((t.hxx * by - t.hxy * bx) / det);
    if (!finite(x, y)) return {x, y, -1.0f};
  }
  for (size_t i = 0; i < k; ++i) cur[i] = im.at(x + offsets_[2 * i], y + offsets_[2 * i + 1]);
  return {x, y, similarity(t.value, cur)};
}

float SubpixelRefinement::patch_difference(const Image& a, const Image& b, float x, float y) const {
  const size_t k = offsets_.size() / 2;
  std::vector<float> va(k), vb(k);
  for (size_t i = 0; i < k; ++i) {
    va[i] = a.at(x + offsets_[2 * i], y + offsets_[2 * i + 1]);
    vb[i] = b.at(x + offsets_[2 * i], y + offsets_[2 * i + 1]);
  }
  Patch t;
  t.value = std::move(vb);
  return patch_difference(a, x, y, t);
}

float SubpixelRefinement::patch_difference(const Image& a, float x, float y, const Patch& t) const {
  const size_t k = offsets_.size() / 2;
  double sum = 0;
  for (size_t i = 0; i < k; ++i) sum += std::abs(a.at(x + offsets_[2 * i], y + offsets_[2 * i + 1]) - t.value[i]);
  return static_cast<float>(sum / static_cast<double>(k));
}

void SubpixelRefinement::refine_point(const Image& im, RefinementPoint& p, PointState& s) const {
  const float max_x = static_cast<float>(im.w - 1), max_y = static_cast<float>(im.h - 1);
  const bool own_limit = finite(p.limit_x, p.limit_y);
  const float limit_x = own_limit ? p.limit_x : p.x, limit_y = own_limit ? p.limit_y : p.y;
  auto trusted = [&](const Patch& t, const Alignment& a) {
    return t.usable && finite(a.x, a.y) && std::hypot(a.x - limit_x, a.y - limit_y) <= options_.max_shift &&
           a.similarity >= options_.min_similarity && a.x >= 0 && a.x <= max_x && a.y >= 0 && a.y <= max_y;
  };
  const Alignment none{p.x, p.y, -1.0f};
  const Alignment from_anchor = s.anchor.usable ? align(im, s.anchor, p.x, p.y) : none;
  const Alignment from_last = s.last.usable ? align(im, s.last, p.x, p.y) : none;
  const bool anchor_found = trusted(s.anchor, from_anchor) && from_anchor.similarity >= options_.anchor_similarity;
  if (anchor_found) {
    p.x = from_anchor.x;
    p.y = from_anchor.y;
    p.refined = true;
  } else if (trusted(s.last, from_last)) {
    p.x = from_last.x;
    p.y = from_last.y;
    p.refined = true;
  }
  bool at_home = anchor_found;
  if (options_.anchor_recovery && s.anchor.usable && finite(s.home_x, s.home_y) &&
      std::hypot(p.x - s.home_x, p.y - s.home_y) > options_.recovery_distance) {
    const Alignment home = align(im, s.anchor, s.home_x, s.home_y);
    // How much the chosen position looks like the query patch.
    float chosen = from_anchor.similarity;
    if (!anchor_found) {
      const size_t k = offsets_.size() / 2;
      std::vector<float> cur(k);
      for (size_t i = 0; i < k; ++i) cur[i] = im.at(p.x + offsets_[2 * i], p.y + offsets_[2 * i + 1]);
      chosen = similarity(s.anchor.value, cur);
    }
    if (finite(home.x, home.y) && std::hypot(home.x - s.home_x, home.y - s.home_y) <= options_.max_shift &&
        home.similarity >= options_.anchor_similarity && home.similarity > chosen + options_.recovery_margin &&
        home.x >= 0 && home.x <= max_x && home.y >= 0 && home.y <= max_y) {
      p.x = home.x;
      p.y = home.y;
      p.refined = p.recovered = true;
      at_home = true;
    }
  }
  if (at_home) s.home_x = p.x, s.home_y = p.y;
  s.last = cut_patch(im, p.x, p.y);
}

void SubpixelRefinement::refine_frame(int64_t frame_index, const torch::Tensor& gray,
                                      std::vector<RefinementPoint>& points) {
  if (gray.dim() != 2 || gray.scalar_type() != torch::kFloat32 || !gray.device().is_cpu())
    throw Error("sub-pixel refinement: the image must be float32 [H, W] on the CPU, got " +
                std::string(c10::toString(gray.scalar_type())) + " " + c10::str(gray.sizes()));
  if (gray.size(0) < 2 || gray.size(1) < 2) throw Error("sub-pixel refinement: the image must be at least 2x2");
  if (frame_index <= last_frame_ || gray.size(0) != height_ || gray.size(1) != width_) reset();
  last_frame_ = frame_index;
  height_ = gray.size(0);
  width_ = gray.size(1);
  const torch::Tensor g = gray.contiguous();
  const Image im{g.data_ptr<float>(), height_, width_};

  // Which points to align (and, under a still camera, which to hold); new
  // states are made here, before the parallel part, so that it only reads the map.
  std::vector<std::pair<RefinementPoint*, PointState*>> work, hold_only;
  for (RefinementPoint& p : points) {
    p.refined = p.recovered = p.held = false;
    if (p.frames_since_query < 0) continue;
    if (p.frames_since_query == 0) {
      if (!finite(p.query_x, p.query_y)) continue;
      PointState& s = states_[p.id];
      s.anchor = cut_patch(im, p.query_x, p.query_y);
      s.last = s.anchor;
      s.home_x = p.query_x, s.home_y = p.query_y;
      s.model_x = p.x, s.model_y = p.y;
      s.out_x = s.home_x, s.out_y = s.home_y;
      continue;
    }
    if (!finite(p.x, p.y)) continue;
    auto found = states_.find(p.id);
    if (!p.visible) {
      if (found != states_.end()) hold_only.emplace_back(&p, &found->second);
      continue;
    }
    if (found == states_.end()) {  // joined after its query frame: start from here
      PointState& s = states_[p.id];
      s.anchor = cut_patch(im, p.x, p.y);
      s.last = s.anchor;
      s.home_x = p.x, s.home_y = p.y;
      s.model_x = p.x, s.model_y = p.y;
      s.out_x = s.home_x, s.out_y = s.home_y;
      continue;
    }
    work.emplace_back(&p, &found->second);
  }

  // A still camera: the model's positions hardly moved since the last frame,
  // and most homes look as they did then.
  bool still = false;
  const bool have_previous = static_cast<int64_t>(previous_.size()) == height_ * width_;
  if (options_.still_hold && have_previous) {
    const Image prev{previous_.data(), height_, width_};
    std::vector<float> motion;
    int64_t homes = 0, stable = 0;
    for (const auto* list : {&work, &hold_only})
      for (const auto& [p, s] : *list) {
        const bool own = finite(p->limit_x, p->limit_y);
        const float mx = own ? p->limit_x : p->x, my = own ? p->limit_y : p->y;
        if (p->visible && finite(s->model_x, s->model_y)) motion.push_back(std::hypot(mx - s->model_x, my - s->model_y));
        if (finite(s->home_x, s->home_y)) {
          ++homes;
          stable += patch_difference(im, prev, s->home_x, s->home_y) <= options_.hold_frame_difference;
        }
      }
    if (motion.size() >= 3 && homes > 0) {
      std::nth_element(motion.begin(), motion.begin() + static_cast<std::ptrdiff_t>(motion.size() / 2), motion.end());
      still = motion[motion.size() / 2] < options_.hold_motion &&
              static_cast<double>(stable) >= options_.hold_stable_share * static_cast<double>(homes);
    }
  }
  still_frames_ = still ? still_frames_ + 1 : 0;
  still = still && still_frames_ >= options_.hold_still_frames;
  const Image prev{have_previous ? previous_.data() : nullptr, height_, width_};
  auto unchanged = [&](const PointState& s, float x, float y) {
    return finite(x, y) && patch_difference(im, prev, x, y) <= options_.hold_frame_difference &&
           patch_difference(im, x, y, s.anchor) <= options_.hold_anchor_difference;
  };
  auto hold = [&](RefinementPoint& p, PointState& s) {
    if (!still) return false;
    // Home first: a still point's place, wherever the model took it.
    float x = s.home_x, y = s.home_y;
    if (!unchanged(s, x, y)) {
      if (!unchanged(s, s.out_x, s.out_y)) return false;
      x = s.out_x, y = s.out_y;
    }
    p.x = x;
    p.y = y;
    p.refined = p.held = true;
    s.last = cut_patch(im, p.x, p.y);
    return true;
  };
  // The model's positions of this frame, for the next one's motion.
  for (const auto* list : {&work, &hold_only})
    for (const auto& [p, s] : *list) {
      const bool own = finite(p->limit_x, p->limit_y);
      s->model_x = own ? p->limit_x : p->x;
      s->model_y = own ? p->limit_y : p->y;
    }
  // Points are independent: the result does not depend on the thread count.
  at::parallel_for(0, static_cast<int64_t>(work.size()), 16, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i)
      if (!hold(*work[i].first, *work[i].second)) refine_point(im, *work[i].first, *work[i].second);
  });
  at::parallel_for(0, static_cast<int64_t>(hold_only.size()), 16, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) hold(*hold_only[i].first, *hold_only[i].second);
  });
  for (const auto* list : {&work, &hold_only})
    for (const auto& [p, s] : *list) s->out_x = p->x, s->out_y = p->y;
  if (options_.still_hold) previous_.assign(g.data_ptr<float>(), g.data_ptr<float>() + height_ * width_);
  std::unordered_set<int64_t> given;
  for (const RefinementPoint& p : points) given.insert(p.id);
  for (auto it = states_.begin(); it != states_.end();) it = given.count(it->first) ? std::next(it) : states_.erase(it);
}

void SubpixelRefinement::reset() {
  states_.clear();
  previous_.clear();
  still_frames_ = 0;
  last_frame_ = -1;
  height_ = width_ = 0;
}

}  // namespace taptr
