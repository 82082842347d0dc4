#include "tracking_session.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <chrono>
#include <sstream>
#include <cmath>
#include <utility>

#include "taptr/runtime/error.h"
#include "taptr/runtime/threads.h"

namespace gsttaptr {

namespace {

using Clock = std::chrono::steady_clock;

std::string point_name(uint32_t id) { return "Point " + std::to_string(id); }

std::string format_xy(double x, double y) {
  std::ostringstream o;
  o << x << ", " << y;
  return o.str();
}

}  // namespace

TrackingSession::TrackingSession(std::unique_ptr<taptr::OnlineTracker> tracker, int model_width, int model_height,
                                 const ConfiguredPoints& points, int threads, bool cpu)
    : tracker_(std::move(tracker)), model_w_(model_width), model_h_(model_height), threads_(threads),
      configured_(points) {
  if (!tracker_) throw taptr::Error("a tracking session needs a tracker");
  tracker_->set_interrupt_flag(&interrupted_);
  if (threads_ == 0 && cpu) tuner_ = std::make_unique<taptr::ThreadCountTuner>(0, config().sliding_window_stride);
  // The configured points take the first ids, whatever is added later.
  std::lock_guard<std::mutex> lock(mutex_);
  for (unsigned i = 0; i < configured_.count(); ++i) known_ids_.push_back(next_id_++);
}

TrackingSession::~TrackingSession() = default;

/* ---- any thread ---- */

int64_t TrackingSession::add_point(double x, double y, std::string* why) {
  std::lock_guard<std::mutex> lock(mutex_);
  std::string problem;
  if (known_w_ > 0)
    problem = taptr::query_point_problem(x, y, known_w_, known_h_);
  else if (!std::isfinite(x) || !std::isfinite(y) || x < 0 || y < 0)
    problem = "point (" + format_xy(x, y) + ") is not a position in a frame";
  if (problem.empty() && next_id_ == UINT32_MAX) problem = "no ids left";
  if (problem.empty() && known_ids_.size() >= static_cast<size_t>(taptr::OnlineTracker::kMaxPoints))
    problem = "too many points: at most " + std::to_string(taptr::OnlineTracker::kMaxPoints);
  if (!problem.empty()) {
    if (why) *why = problem;
    return -1;
  }
  Edit e{Edit::Add, next_id_++};
  e.fractions = known_w_ > 0;
  e.x = e.fractions ? x / (known_w_ - 1) : x;
  e.y = e.fractions ? y / (known_h_ - 1) : y;
  pending_.push_back(e);
  known_ids_.push_back(e.id);  // the largest id so far: stays sorted
  return e.id;
}

bool TrackingSession::remove_point(uint32_t id) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = std::lower_bound(known_ids_.begin(), known_ids_.end(), id);
  if (it == known_ids_.end() || *it != id) return false;
  known_ids_.erase(it);
  pending_.push_back(Edit{Edit::Remove, id});
  return true;
}

void TrackingSession::clear_points() {
  std::lock_guard<std::mutex> lock(mutex_);
  known_ids_.clear();
  pending_.push_back(Edit{Edit::Clear});
}

void TrackingSession::interrupt() { interrupted_ = true; }

/* ---- streaming thread ---- */

void TrackingSession::warn(const std::string& message) {
  std::lock_guard<std::mutex> lock(mutex_);
  warnings_.push_back(message);
}

std::vector<std::string> TrackingSession::take_warnings() {
  std::lock_guard<std::mutex> lock(mutex_);
  return std::exchange(warnings_, {});
}

void TrackingSession::set_frame_size(int width, int height) {
  if (width == width_ && height == height_) return;
  const bool was_sized = width_ > 0;
  width_ = width;
  height_ = height;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    known_w_ = width;
    known_h_ = height;
  }
  if (was_sized && running_) cut();  // the held frames leave at their own size
}

/* The configured points, once the first frame's size is known. */
void TrackingSession::resolve_configured_points() {
  if (configured_resolved_ || width_ <= 0) return;
  configured_resolved_ = true;
  uint32_t id = 0;
  const double w1 = width_ - 1, h1 = height_ - 1;
  auto add = [&](uint32_t pid, const QueryPoint& q) {
    const std::string problem = taptr::query_point_problem(q.x, q.y, width_, height_);
    if (!problem.empty()) {
      warn(point_name(pid) + ": " + problem + "; ignored");
      std::lock_guard<std::mutex> lock(mutex_);
      known_ids_.erase(std::remove(known_ids_.begin(), known_ids_.end(), pid), known_ids_.end());
      return;
    }
    Point p;
    p.id = pid;
    p.query_frame = static_cast<uint64_t>(q.frame);
    p.qx = q.x / w1;
    p.qy = q.y / h1;
    points_[pid] = p;
  };
  for (const QueryPoint& q : configured_.listed) add(id++, q);
  const unsigned grid = configured_.grid_size * configured_.grid_size;
  if (grid > 0) {
    Region region{0, 0, static_cast<double>(width_), static_cast<double>(height_)};
    if (configured_.grid_region_set && !clip_region(configured_.grid_region, width_, height_, &region)) {
      warn("The grid region is outside the " + std::to_string(width_) + "x" + std::to_string(height_) +
           " frame; no grid");
      std::lock_guard<std::mutex> lock(mutex_);
      for (uint32_t k = id; k < id + grid; ++k)
        known_ids_.erase(std::remove(known_ids_.begin(), known_ids_.end(), k), known_ids_.end());
    } else {
      const auto cells = grid_points(static_cast<int>(configured_.grid_size), region);
      for (unsigned k = 0; k < grid; ++k) add(id + k, cells[k]);
    }
    id += grid;
  }
  for (const QueryPoint& q : configured_.from_file) add(id++, q);
  // Edits made before the first frame may have removed some of them.
  std::lock_guard<std::mutex> lock(mutex_);
  for (auto it = points_.begin(); it != points_.end();)
    it = std::binary_search(known_ids_.begin(), known_ids_.end(), it->first) ? std::next(it) : points_.erase(it);
}

/* Adds a point to the tracker; false (and a warning) if the tracker refuses. */
bool TrackingSession::track(const Point& p) {
  const int64_t frame = std::max<int64_t>(0, static_cast<int64_t>(p.query_frame) - static_cast<int64_t>(tracking_base_));
  try {
    tracker_->add_point_with_id(p.id, frame, std::clamp(p.qx, 0.0, 1.0) * (model_w_ - 1), std::clamp(p.qy, 0.0, 1.0) * (model_h_ - 1),
                                model_w_, model_h_);
    return true;
  } catch (const taptr::Error& e) {
    warn(point_name(p.id) + " is not tracked: " + e.what());
    return false;
  }
}

void TrackingSession::apply_edits() {
  std::vector<Edit> edits;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    edits.swap(pending_);
  }
  std::vector<uint32_t> refused;
  for (const Edit& e : edits) {
    switch (e.kind) {
      case Edit::Add: {
        Point p;
        p.id = e.id;
        p.query_frame = next_frame_;
        p.added_at_run_time = true;
        if (e.fractions) {
          p.qx = e.x;
          p.qy = e.y;
        } else {
          const std::string problem = taptr::query_point_problem(e.x, e.y, width_, height_);
          if (!problem.empty()) {
            warn(point_name(e.id) + ": " + problem + "; ignored");
            refused.push_back(e.id);
            break;
          }
          p.qx = e.x / (width_ - 1);
          p.qy = e.y / (height_ - 1);
        }
        points_[p.id] = p;
        if (running_ && !track(p)) {
          points_.erase(p.id);
          refused.push_back(p.id);
        }
        break;
      }
      case Edit::Remove:
        if (points_.erase(e.id) > 0 && running_) tracker_->remove_point(e.id);
        break;
      case Edit::Clear:
        points_.clear();
        if (running_) tracker_->clear_points();
        break;
    }
  }
  if (!refused.empty()) {
    std::lock_guard<std::mutex> lock(mutex_);
    for (uint32_t id : refused)
      known_ids_.erase(std::remove(known_ids_.begin(), known_ids_.end(), id), known_ids_.end());
  }
}

void TrackingSession::start_tracking() {
  running_ = true;
  tracking_base_ = next_frame_;
  std::vector<uint32_t> refused;
  for (const auto& [id, p] : points_)
    if (!track(p)) refused.push_back(id);
  for (uint32_t id : refused) points_.erase(id);
  std::lock_guard<std::mutex> lock(mutex_);
  for (uint32_t id : refused)
    known_ids_.erase(std::remove(known_ids_.begin(), known_ids_.end(), id), known_ids_.end());
}

/* No points left: the held frames leave with none. */
void TrackingSession::stop_tracking() {
  running_ = false;
  tracker_->reset();
  for (HeldItem& it : items_)
    if (it.is_frame && !it.ready) {
      it.points.clear();
      it.ready = true;
    }
}

bool TrackingSession::prepare_frame() {
  resolve_configured_points();
  apply_edits();
  if (points_.empty()) {
    if (running_) stop_tracking();
    return false;
  }
  if (!running_) start_tracking();
  return !points_.empty();
}

void TrackingSession::apply_threads() {
  if (tuner_) {
    tuner_->before_frame();
  } else if (threads_ > 0 && at::get_num_threads() != threads_) {
    // LibTorch's OpenMP setting is the calling thread's: set it here, on the streaming thread.
    taptr::set_cpu_threads(threads_);
  }
}

size_t TrackingSession::push_frame(void* payload, const torch::Tensor& rgb, const torch::Tensor& detail,
                                 int64_t timestamp) {
  if (!running_) throw taptr::Error("internal: a frame pushed for tracking without points");
  HeldItem it = next_frame_item(payload);
  it.tracked = true;
  it.tracker_index = static_cast<int64_t>(it.frame - tracking_base_);
  items_.push_back(std::move(it));
  apply_threads();
  const auto t0 = Clock::now();
  const auto results = tracker_->push(rgb, timestamp, detail);
  if (tuner_) tuner_->after_frame(std::chrono::duration<double>(Clock::now() - t0).count());
  return take_results(results);
}

void TrackingSession::pass_frame(void* payload) {
  HeldItem it = next_frame_item(payload);
  it.ready = true;
  items_.push_back(std::move(it));
}

HeldItem TrackingSession::next_frame_item(void* payload) {
  HeldItem it;
  it.payload = payload;
  it.is_frame = true;
  it.frame = next_frame_++;
  it.width = width_;
  it.height = height_;
  return it;
}

void TrackingSession::push_event(void* payload) {
  HeldItem it;
  it.payload = payload;
  it.ready = true;
  items_.push_back(std::move(it));
}

/* Every result belongs to a held frame, in order; one that does not is a
 * bug, not something to step over (the queue would grow). */
size_t TrackingSession::take_results(const std::vector<taptr::FrameResult>& results) {
  auto it = items_.begin();
  const double mw = model_w_ - 1, mh = model_h_ - 1;
  for (const taptr::FrameResult& r : results) {
    while (it != items_.end() && !(it->tracked && !it->ready && it->tracker_index == r.index)) ++it;
    if (it == items_.end())
      throw taptr::Error("internal: the tracker returned frame " + std::to_string(r.index) +
                         ", which is not held");
    it->points.clear();
    for (const taptr::PointResult& pr : r.points) {
      if (points_.count(static_cast<uint32_t>(pr.id)) == 0) continue;  // removed since
      FramePoint p;
      p.id = static_cast<uint32_t>(pr.id);
      p.x = static_cast<float>(pr.x / mw * (it->width - 1));
      p.y = static_cast<float>(pr.y / mh * (it->height - 1));
      p.visibility = pr.visibility;
      p.tracking = pr.status == taptr::PointStatus::Tracking;
      it->points.push_back(p);
    }
    it->ready = true;
    ++it;
  }
  return results.size();
}

void TrackingSession::cut() {
  if (!running_) return;
  take_results(tracker_->continue_after_cut());  // its frame numbering goes on
}

std::vector<HeldItem> TrackingSession::flush() {
  std::vector<HeldItem> dropped = std::exchange(items_, {});
  tracker_->reset();
  running_ = false;
  next_frame_ = 0;
  tracking_base_ = 0;
  // Points added at run time were queried on "the next frame": after a
  // flush that is frame 0 again, at the position they were added at.
  for (auto& [id, p] : points_)
    if (p.added_at_run_time) p.query_frame = 0;
  interrupted_ = false;
  return dropped;
}

std::vector<HeldItem> TrackingSession::take_ready() {
  size_t n = 0;
  while (n < items_.size() && items_[n].ready) ++n;
  std::vector<HeldItem> out(std::make_move_iterator(items_.begin()), std::make_move_iterator(items_.begin() + n));
  items_.erase(items_.begin(), items_.begin() + n);
  return out;
}

size_t TrackingSession::held_events() const {
  return static_cast<size_t>(std::count_if(items_.begin(), items_.end(), [](const HeldItem& it) { return !it.is_frame; }));
}

std::vector<HeldItem> TrackingSession::take_all() { return std::exchange(items_, {}); }

}  // namespace gsttaptr
