#include "taptr/tracking/online_tracker.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <sstream>
#include <unordered_map>

#include <torch/cuda.h>

#include "taptr/io/tap_clip.h"
#include "taptr/model/logit.h"
#include "taptr/model/window_schedule.h"
#include "taptr/model/window_update.h"
#include "taptr/runtime/error.h"
#include "taptr/tracking/frame_preprocessing.h"

namespace taptr {

EmitMode parse_emit_mode(const std::string& name) {
  if (name == "final") return EmitMode::Final;
  if (name == "low-latency") return EmitMode::LowLatency;
  throw Error("emit mode \"" + name + "\": expected final or low-latency");
}

struct OnlineTracker::Point {
  int64_t id;
  int64_t query_frame;
  float xn, yn;                 // normalised query position
  torch::Tensor initial_content;  // [C] (F0), from the query frame's memory
};

struct OnlineTracker::Frame {
  int64_t index, timestamp, width, height;
  torch::Tensor memory;  // [Len, C], kept while held so points can be added at this frame
  FrameFeatures features;
  torch::Tensor loc;      // [D, N, 4] location logits per decoder layer
  torch::Tensor vis;      // [D, N, 3] visibility logits per decoder layer
  torch::Tensor content;  // [N, C]
  torch::Tensor gray;     // [input_h, input_w] float, CPU: the refinement's image, until emitted
  // [H', W'] float32 or uint8 (as the detail came), CPU: the picture at the frame's own size (or the detail
  // image pushed with it), when larger than the model input; until emitted.
  torch::Tensor gray_frame_size;
  bool emitted = false;
};

struct OnlineTracker::Edit {
  enum Kind { Add, Remove, Clear } kind;
  int64_t id = -1;
  int64_t frame = -1;  // from index_base_
  double x = 0, y = 0;
  int64_t width = 0, height = 0;
  bool normalised = false;  // x, y are fractions of the frame (a point queried again after a cut)
  // A point queried again after a cut keeps its query appearance (F0): for
  // footage that goes on across the cut (a new frame size, a gap), content
  // sampled again at the last position would be that of whatever covers the
  // point there, or a pixel or two off it.
  torch::Tensor initial_content;
};

namespace {

using Clock = std::chrono::steady_clock;

double elapsed(Clock::time_point t0, const torch::Device& d) {
  if (d.is_cuda()) torch::cuda::synchronize();
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace

OnlineTracker::OnlineTracker(TaptrModel model, OnlineOptions options) : model_(std::move(model)), options_(options) {
  const ModelConfig& c = model_->config();
  S_ = c.sliding_window_size;
  K_ = c.sliding_window_stride;
  D_ = c.dec_layers;
  C_ = c.hidden_dim;
  if (options_.content_padding_gap < 1) throw Error("content padding gap must be at least 1");
  if (options_.stream_length == 0 || options_.stream_length < -1) throw Error("stream length must be positive or -1 (unknown)");
  model_->to(options_.device);
  model_->eval();
  input_h_ = options_.input_height > 0 ? options_.input_height : c.input_height;
  input_w_ = options_.input_width > 0 ? options_.input_width : c.input_width;
  if (input_h_ < 32 || input_w_ < 32 || input_h_ > 4096 || input_w_ > 4096)
    throw Error("model input size must be within [32, 4096] pixels per side");
  levels_ = model_->feature_levels(input_h_, input_w_);
  SubpixelRefinementOptions refinement;
  refinement.anchor_recovery = options_.subpixel_refinement_recovery;
  refinement.still_hold = options_.subpixel_refinement_still_hold;
  refinement_ = SubpixelRefinement(refinement);
  frame_size_refinement_ = SubpixelRefinement(refinement);
  reset();
}

OnlineTracker::~OnlineTracker() = default;

void OnlineTracker::reset() {
  frames_.clear();
  points_.clear();
  edits_.clear();
  pending_points_ = 0;
  index_base_ = 0;
  next_index_ = 0;
  next_head_ = 0;
  last_decoded_tail_ = -1;
  provisional_done_ = false;
  auto opts = torch::TensorOptions().device(options_.device).dtype(torch::kFloat32);
  carry_loc_ = torch::zeros({D_, 0, 4}, opts);
  carry_vis_ = torch::zeros({D_, 0, 3}, opts);
  carry_content_ = torch::zeros({0, C_}, opts);
  refinement_.reset();
  frame_size_refinement_.reset();
  late_query_motion_.reset();
  reacquisition_.reset();
  visibility_check_.reset();
  last_position_.clear();
}

void OnlineTracker::check_interrupt(const char* stage) const {
  if (stage_hook_) stage_hook_(stage);
  if (interrupt_ && interrupt_->load()) throw Interrupted("interrupted");
}

int64_t OnlineTracker::latency_frames() const { return options_.mode == EmitMode::Final ? S_ - 1 : K_ - 1; }

int64_t OnlineTracker::frames_held() const { return static_cast<int64_t>(frames_.size()); }

int64_t OnlineTracker::num_points() const { return pending_points_; }

int64_t OnlineTracker::num_support_points() const {
  int64_t n = 0;
  for (const auto& p : points_) n += p->id >= kFirstSupportId;
  for (const auto& e : edits_) n += e.kind == Edit::Add && e.id >= kFirstSupportId;  // only ever added
  return n;
}

OnlineTracker::Frame* OnlineTracker::held(int64_t index) {
  for (auto& f : frames_)
    if (f->index == index) return f.get();
  return nullptr;
}

std::string query_point_problem(double x, double y, int64_t width, int64_t height) {
  std::ostringstream o;
  o << "point (" << x << ", " << y << ")";
  if (!std::isfinite(x) || !std::isfinite(y)) return o.str() + ": coordinates must be finite numbers";
  if (x < 0 || y < 0 || x > width - 1 || y > height - 1)
    return o.str() + " is outside the " + std::to_string(width) + "x" + std::to_string(height) + " frame (x in [0, " +
           std::to_string(width - 1) + "], y in [0, " + std::to_string(height - 1) + "])";
  return "";
}

void OnlineTracker::check_query(double x, double y, int64_t width, int64_t height) const {
  const std::string problem = query_point_problem(x, y, width, height);
  if (!problem.empty()) throw Error(problem);
}

int64_t OnlineTracker::add_point(int64_t frame_index, double x, double y, int64_t width, int64_t height) {
  const int64_t id = next_id_;
  add_point_with_id(id, frame_index, x, y, width, height);
  return id;
}

void OnlineTracker::add_point_with_id(int64_t id, int64_t frame_index, double x, double y, int64_t width,
                                      int64_t height) {
  if (id < 0) throw Error("point id " + std::to_string(id) + " is negative");
  if (id >= kFirstSupportId) throw Error("point id " + std::to_string(id) + " is too large (ids from 2^62 on are reserved)");
  if (has_point(id)) throw Error("point id " + std::to_string(id) + " is already in use");
  // The caller's points; support points, laid only when there were fewer than
  // support_points at the first frame, may add at most that many more.
  if (pending_points_ >= kMaxPoints)
    throw Error("too many points: at most " + std::to_string(kMaxPoints) +
                " (spatial self-attention memory grows with the square of the number of points)");
  const int64_t oldest = frames_.empty() ? next_index_ : frames_.front()->index;
  const int64_t frame = frame_index - index_base_;
  if (frame < oldest)
    throw Error("cannot add a point at frame " + std::to_string(frame_index) + ": frames before " +
                std::to_string(oldest + index_base_) + " are no longer held");
  if (const Frame* f = held(frame)) {
    width = f->width;
    height = f->height;
  } else if (width < 2 || height < 2) {
    throw Error("adding a point at frame " + std::to_string(frame_index) +
                ", which has not been pushed yet, needs that frame's width and height");
  }
  check_query(x, y, width, height);
  edits_.push_back(Edit{Edit::Add, id, frame, x, y, width, height});
  ++pending_points_;
  next_id_ = std::max(next_id_, id + 1);
}

bool OnlineTracker::has_point(int64_t id) const {
  if (id >= kFirstSupportId) return false;  // support points are not the caller's
  // Known = active, or added and not yet applied, and not removed since.
  bool known = false;
  for (const auto& p : points_) known = known || p->id == id;
  for (const auto& e : edits_) {
    if (e.kind == Edit::Add && e.id == id) known = true;
    if (e.kind == Edit::Remove && e.id == id) known = false;
    if (e.kind == Edit::Clear) known = false;
  }
  return known;
}

void OnlineTracker::remove_point(int64_t id) {
  if (!has_point(id)) throw Error("no point with id " + std::to_string(id));
  edits_.push_back({Edit::Remove, id});
  --pending_points_;
}

void OnlineTracker::clear_points() {
  edits_.push_back({Edit::Clear});
  pending_points_ = 0;
}

torch::Tensor OnlineTracker::init_loc(const Point& p) const {
  auto xy = torch::tensor({p.xn, p.yn}, torch::TensorOptions().dtype(torch::kFloat32)).to(options_.device);
  return torch::cat({inverse_sigmoid(xy), torch::zeros({2}, xy.options())});
}

// A grid over the first frame, with about as many cells as the caller's
// points fall short of support_points, in the frame's aspect.
void OnlineTracker::add_support_points(int64_t width, int64_t height) {
  const int64_t wanted = std::min(options_.support_points, kMaxPoints) - pending_points_;
  if (pending_points_ == 0 || wanted <= 0) return;
  const double aspect = static_cast<double>(width) / static_cast<double>(height);
  const int64_t cols = std::max<int64_t>(1, std::llround(std::sqrt(static_cast<double>(wanted) * aspect)));
  const int64_t rows = std::max<int64_t>(1, (wanted + cols - 1) / cols);
  int64_t id = kFirstSupportId;
  for (int64_t r = 0; r < rows; ++r)
    for (int64_t c = 0; c < cols; ++c) {
      Edit e;
      e.kind = Edit::Add;
      e.id = id++;
      e.frame = 0;
      e.x = (static_cast<double>(c) + 0.5) / static_cast<double>(cols);
      e.y = (static_cast<double>(r) + 0.5) / static_cast<double>(rows);
      e.normalised = true;
      edits_.push_back(e);
    }
}

void OnlineTracker::apply_edits() {
  std::vector<Edit> keep;
  auto remove_columns = [&](const std::vector<int64_t>& cols) {
    if (cols.empty()) return;
    std::vector<int64_t> kept;
    for (int64_t n = 0; n < static_cast<int64_t>(points_.size()); ++n)
      if (std::find(cols.begin(), cols.end(), n) == cols.end()) kept.push_back(n);
    for (int64_t n : cols) last_position_.erase(points_[n]->id);
    select_columns(kept);
  };
  for (auto& e : edits_) {
    if (e.kind == Edit::Clear) {  // the caller's points; support points stay
      std::vector<int64_t> all;
      for (int64_t n = 0; n < static_cast<int64_t>(points_.size()); ++n)
        if (points_[n]->id < kFirstSupportId) all.push_back(n);
      remove_columns(all);
      // Pending adds before a clear are dropped too.
      keep.erase(std::remove_if(keep.begin(), keep.end(), [](const Edit& k) { return k.id < kFirstSupportId; }), keep.end());
      continue;
    }
    if (e.kind == Edit::Remove) {
      bool found = false;
      for (int64_t n = 0; n < static_cast<int64_t>(points_.size()); ++n)
        if (points_[n]->id == e.id) {
          remove_columns({n});
          found = true;
          break;
        }
      if (!found)  // still pending: drop the add
        keep.erase(std::remove_if(keep.begin(), keep.end(), [&](const Edit& k) { return k.kind == Edit::Add && k.id == e.id; }),
                   keep.end());
      continue;
    }
    Frame* f = held(e.frame);
    if (!f) {  // its frame has not arrived yet
      keep.push_back(e);
      continue;
    }
    auto p = std::make_unique<Point>();
    p->id = e.id;
    p->query_frame = e.frame;
    p->xn = static_cast<float>(e.normalised ? e.x : e.x / static_cast<double>(e.width - 1));
    p->yn = static_cast<float>(e.normalised ? e.y : e.y / static_cast<double>(e.height - 1));
    if (e.initial_content.defined()) {
      p->initial_content = e.initial_content;
    } else {
      auto xy = torch::tensor({p->xn, p->yn}, torch::kFloat32).to(options_.device).view({1, 2});
      auto samples = model_->sample_query_features(f->memory, xy, levels_, options_.official_hw_swap);
      p->initial_content = model_->initial_content(samples)[0];
    }
    // Every held frame and the carry start from the query state.
    auto loc = init_loc(*p).view({1, 1, 4}).expand({D_, 1, 4});
    auto vis = torch::tensor({0.f, 1.f, 0.f}, torch::kFloat32).to(options_.device).view({1, 1, 3}).expand({D_, 1, 3});
    auto content = p->initial_content.view({1, C_});
    for (auto& fr : frames_) {
      fr->loc = torch::cat({fr->loc, loc}, 1);
      fr->vis = torch::cat({fr->vis, vis}, 1);
      fr->content = torch::cat({fr->content, content}, 0);
    }
    carry_loc_ = torch::cat({carry_loc_, loc}, 1);
    carry_vis_ = torch::cat({carry_vis_, vis}, 1);
    carry_content_ = torch::cat({carry_content_, content}, 0);
    points_.push_back(std::move(p));
  }
  edits_ = std::move(keep);
  keep_points_in_id_order();
}

// The spatial self-attention sums over the points: in id order, the sums
// (and so the tracks, to the last bit) do not depend on the order of adds.
void OnlineTracker::keep_points_in_id_order() {
  const auto by_id = [](const std::unique_ptr<Point>& a, const std::unique_ptr<Point>& b) { return a->id < b->id; };
  if (std::is_sorted(points_.begin(), points_.end(), by_id)) return;
  std::vector<int64_t> order(points_.size());
  for (size_t n = 0; n < order.size(); ++n) order[n] = static_cast<int64_t>(n);
  std::sort(order.begin(), order.end(), [&](int64_t a, int64_t b) { return points_[a]->id < points_[b]->id; });
  select_columns(order);
}

// Keeps the points (and their columns in every buffer) listed, in that order.
void OnlineTracker::select_columns(const std::vector<int64_t>& columns) {
  auto idx = torch::tensor(columns, torch::kLong).to(options_.device);
  for (auto& f : frames_) {
    f->loc = f->loc.index_select(1, idx);
    f->vis = f->vis.index_select(1, idx);
    f->content = f->content.index_select(0, idx);
  }
  carry_loc_ = carry_loc_.index_select(1, idx);
  carry_vis_ = carry_vis_.index_select(1, idx);
  carry_content_ = carry_content_.index_select(0, idx);
  std::vector<std::unique_ptr<Point>> selected;
  for (int64_t n : columns) selected.push_back(std::move(points_[n]));
  points_ = std::move(selected);
}

std::vector<FrameResult> OnlineTracker::push(const torch::Tensor& frame, int64_t timestamp,
                                            const torch::Tensor& detail) {
  torch::InferenceMode inference;
  if (frame.dim() != 3 || frame.size(2) != 3 || frame.scalar_type() != torch::kUInt8)
    throw Error("frame must be uint8 [H, W, 3] RGB, got " + std::string(c10::toString(frame.scalar_type())) + " " +
                c10::str(frame.sizes()));
  if (frame.size(0) < 2 || frame.size(1) < 2) throw Error("frame must be at least 2x2 pixels");
  if (detail.defined() && (detail.dim() != 2 || detail.size(0) < 2 || detail.size(1) < 2 ||
                           (detail.scalar_type() != torch::kUInt8 && detail.scalar_type() != torch::kFloat32)))
    throw Error("detail image must be uint8 or float32 gray [H, W], at least 2x2, got " +
                std::string(c10::toString(detail.scalar_type())) + " " + c10::str(detail.sizes()));
  if (length_known() && next_index_ >= options_.stream_length)
    throw Error("the stream was declared " + std::to_string(options_.stream_length) + " frames long");
  check_interrupt("frame-encode");
  auto t0 = Clock::now();
  auto x = prepare_frames(frame.unsqueeze(0).to(options_.device), input_h_, input_w_);
  timings_.preprocess_s += elapsed(t0, options_.device);

  EncodeTiming et;
  auto memory = model_->encode_frames(x, nullptr, -1, &et)[0];
  timings_.backbone_s += et.backbone_s;
  timings_.input_proj_s += et.input_proj_s;
  timings_.encoder_s += et.encoder_s;
  t0 = Clock::now();
  auto f = std::make_unique<Frame>();
  f->index = next_index_++;
  f->timestamp = timestamp;
  f->height = frame.size(0);
  f->width = frame.size(1);
  f->memory = memory;
  f->features = model_->transformer->decoder->frame_features(memory, levels_);
  timings_.frame_features_s += elapsed(t0, options_.device);
  ++timings_.frames;
  check_interrupt("frame-encoded");
  if (options_.subpixel_refinement) {
    const auto tg = Clock::now();
    const torch::Tensor gray = prepare_gray(frame, f->height, f->width);
    f->gray = resize_gray(gray, input_h_, input_w_);
    const torch::Tensor& large = detail.defined() ? detail : gray;
    if (options_.subpixel_refinement_at_frame_size && (large.size(1) > input_w_ || large.size(0) > input_h_))
      f->gray_frame_size = large.to(torch::kCPU).contiguous();  // uint8 details stay uint8 while held
    timings_.refinement_s += std::chrono::duration<double>(Clock::now() - tg).count();
  }
  f->loc = carry_loc_.clone();
  f->vis = carry_vis_.clone();
  f->content = carry_content_.clone();
  const bool first_frame = f->index == 0;
  const int64_t width = f->width, height = f->height;
  frames_.push_back(std::move(f));
  if (first_frame) add_support_points(width, height);

  std::vector<FrameResult> out;
  const int64_t t = next_index_ - 1;
  if (options_.mode == EmitMode::LowLatency && !provisional_done_ && last_decoded_tail_ < 0 && t == S_ - K_ - 1) {
    decode_window(0, 0, true, true, out);
    provisional_done_ = true;
  }
  if (t - next_head_ == S_ - 1 && (!length_known() || next_head_ + S_ <= options_.stream_length)) {
    const bool last = length_known() && next_head_ + S_ == options_.stream_length;
    decode_window(next_head_, next_head_ / K_, last, false, out);
    next_head_ += K_;
  }
  if (length_known() && next_index_ == options_.stream_length) {
    for (auto& r : finish()) out.push_back(std::move(r));
    return out;
  }
  emit_ready(out, false);
  release_unneeded();
  return out;
}

std::vector<FrameResult> OnlineTracker::finish() {
  torch::InferenceMode inference;
  std::vector<FrameResult> out;
  const int64_t L = next_index_;
  if (L > 0) {
    if (L < S_) {
      decode_window(0, 0, true, false, out);  // short stream: one window padded with the last frame
    } else if (length_known() && L == options_.stream_length) {
      if (last_decoded_tail_ < L - 1) {
        const int64_t head = L - S_;  // the official last window, shifted back
        const int64_t count = (L - S_) / K_ + 1;
        decode_window(head, count, true, false, out);
      }
    } else if (last_decoded_tail_ < L - 1) {
      decode_window(next_head_, next_head_ / K_, true, false, out);  // padded with the last frame
    }
  }
  emit_ready(out, true);
  reset();
  return out;
}

std::vector<FrameResult> OnlineTracker::continue_after_cut() {
  if (length_known()) throw Error("a stream of declared length cannot be cut");
  torch::InferenceMode inference;
  std::vector<FrameResult> out;
  const int64_t L = next_index_;
  if (L == 0) return out;
  if (L < S_)
    decode_window(0, 0, true, false, out);
  else if (last_decoded_tail_ < L - 1)
    decode_window(next_head_, next_head_ / K_, true, false, out);  // padded with the last frame
  else
    apply_edits();
  emit_ready(out, true);
  // decode_window applied every edit of a held frame: what is left is for frames to come.
  std::vector<Edit> again;  // support points are not carried: a new grid comes with the next frame
  for (const auto& p : points_) {
    if (p->id >= kFirstSupportId) continue;
    Edit e{Edit::Add, p->id};
    e.normalised = true;
    e.x = p->xn;
    e.y = p->yn;
    if (p->query_frame < L) {
      e.frame = 0;
      auto last = last_position_.find(p->id);
      if (last != last_position_.end()) {
        e.x = last->second.first;
        e.y = last->second.second;
      }
      e.initial_content = p->initial_content;
    } else {
      e.frame = p->query_frame - L;
    }
    again.push_back(e);
  }
  for (Edit e : edits_) {
    if (e.kind == Edit::Add && e.id >= kFirstSupportId) continue;
    if (e.kind == Edit::Add) e.frame -= L;
    again.push_back(e);
  }
  const int64_t base = index_base_ + L, pending = pending_points_, next_id = next_id_;
  reset();
  index_base_ = base;
  next_id_ = next_id;
  edits_ = std::move(again);
  pending_points_ = pending;
  return out;
}

void OnlineTracker::decode_window(int64_t head, int64_t window_id, bool is_last, bool provisional,
                                  std::vector<FrameResult>& out) {
  apply_edits();
  // The window's frames; beyond the newest frame, copies of it (padding).
  std::vector<Frame*> wf;
  std::vector<std::unique_ptr<Frame>> padding;
  Frame* newest = frames_.back().get();
  for (int64_t i = head; i < head + S_; ++i) {
    if (i < next_index_) {
      Frame* f = held(i);
      if (!f) throw Error("internal: frame " + std::to_string(i) + " of a window is no longer held");
      wf.push_back(f);
    } else {
      auto copy = std::make_unique<Frame>();
      copy->index = i;
      copy->timestamp = newest->timestamp;
      copy->width = newest->width;
      copy->height = newest->height;
      copy->features = newest->features;
      copy->loc = carry_loc_.clone();
      copy->vis = carry_vis_.clone();
      copy->content = carry_content_.clone();
      copy->emitted = true;  // never reported
      wf.push_back(copy.get());
      padding.push_back(std::move(copy));
    }
  }
  const int64_t N = static_cast<int64_t>(points_.size());
  auto emit_window_frames = [&](const std::vector<torch::Tensor>* loc_last, const std::vector<torch::Tensor>* vis_last) {
    if (options_.mode != EmitMode::LowLatency) return;
    for (size_t s = 0; s < wf.size(); ++s) {
      Frame* f = wf[s];
      if (f->emitted) continue;
      if (loc_last) {
        FrameResult r = result_of(*f);
        // Provisional results come from the window's outputs, not the buffers.
        auto xy = torch::sigmoid((*loc_last)[s].narrow(-1, 0, 2)).cpu();
        auto v = torch::sigmoid((*vis_last)[s].select(-1, 1)).cpu();
        for (int64_t n = 0; n < N; ++n) {
          r.points[n].x = xy[n][0].item<float>() * static_cast<float>(f->width - 1);
          r.points[n].y = xy[n][1].item<float>() * static_cast<float>(f->height - 1);
          r.points[n].visibility = v[n].item<float>();
        }
        emit(*f, std::move(r), out);
      } else {
        emit(*f, result_of(*f), out);
      }
    }
  };
  if (!provisional) last_decoded_tail_ = std::max(last_decoded_tail_, head + S_ - 1);

  std::vector<int64_t> frame_idx;
  for (auto* f : wf) frame_idx.push_back(f->index);
  auto dev = options_.device;
  auto fi = torch::tensor(frame_idx, torch::kLong).to(dev).unsqueeze(1);  // [S, 1]
  std::vector<int64_t> qf;
  for (const auto& p : points_) qf.push_back(p->query_frame);
  auto q = torch::tensor(qf, torch::kLong).to(dev).unsqueeze(0);  // [1, N]
  auto update = (fi > q);
  auto tracking = (fi >= q);
  if (N == 0 || !update.any().item<bool>()) {
    // Nothing to update: the official code skips the window entirely.
    emit_window_frames(nullptr, nullptr);
    return;
  }

  check_interrupt("window-decode");
  auto t0 = Clock::now();
  std::vector<torch::Tensor> locs, viss, contents;
  WindowFeatures features;
  for (auto* f : wf) {
    locs.push_back(f->loc);
    viss.push_back(f->vis);
    contents.push_back(f->content);
    features.push_back(&f->features);
  }
  auto loc = torch::stack(locs, 0);  // [S, D, N, 4]
  auto vis = torch::stack(viss, 0);  // [S, D, N, 3]
  WindowBuffers in;
  for (int64_t l = 0; l < D_; ++l) {
    in.loc_logits.push_back(loc.select(1, l));
    in.vis_logits.push_back(vis.select(1, l));
  }
  in.content = torch::stack(contents, 0);
  std::vector<torch::Tensor> f0;
  for (const auto& p : points_) f0.push_back(p->initial_content);
  in.initial_content = torch::stack(f0, 0).unsqueeze(0).expand({S_, N, C_});
  auto dec = model_->transformer->decoder->forward(in.content, in.loc_logits.back(), update, tracking, features, levels_,
                                                   options_.official_hw_swap);
  timings_.decoder_s += elapsed(t0, dev);
  check_interrupt("window-decoded");
  t0 = Clock::now();
  WindowBuffers res = updated_window_buffers(model_, in, dec, update, false);
  if (provisional) {
    std::vector<torch::Tensor> ll, vl;
    for (int64_t s = 0; s < S_; ++s) {
      ll.push_back(res.loc_logits.back()[s]);
      vl.push_back(res.vis_logits.back()[s]);
    }
    emit_window_frames(&ll, &vl);
    timings_.update_s += elapsed(t0, dev);
    return;
  }
  auto new_loc = torch::stack(res.loc_logits, 1);  // [S, D, N, 4]
  auto new_vis = torch::stack(res.vis_logits, 1);
  for (int64_t s = 0; s < S_; ++s) {
    wf[s]->loc = new_loc[s].contiguous();
    wf[s]->vis = new_vis[s].contiguous();
    wf[s]->content = res.content[s].contiguous();
  }
  ++timings_.windows;
  if (!is_last) {
    // Copy-forward of the tail to the frames to come (official "padding_newest").
    Frame* tail = wf.back();
    carry_loc_ = tail->loc.clone();
    carry_vis_ = tail->vis.clone();
    int64_t gap = options_.content_padding_gap;
    if (length_known())
      gap = model_->config().dropout_update_query_between_window > 0 ? content_padding_gap(options_.stream_length) : 1;
    if (window_id % gap == 0) carry_content_ = tail->content.clone();
  }
  timings_.update_s += elapsed(t0, dev);
  emit_window_frames(nullptr, nullptr);
}

FrameResult OnlineTracker::result_of(Frame& f) {
  FrameResult r;
  r.index = f.index + index_base_;
  r.timestamp = f.timestamp;
  r.width = f.width;
  r.height = f.height;
  const int64_t N = static_cast<int64_t>(points_.size());
  if (N == 0) return r;
  auto xy = torch::sigmoid(f.loc[D_ - 1].narrow(-1, 0, 2)).cpu().contiguous();
  auto v = torch::sigmoid(f.vis[D_ - 1].select(-1, 1)).cpu().contiguous();
  auto xa = xy.accessor<float, 2>();
  auto va = v.accessor<float, 1>();
  for (int64_t n = 0; n < N; ++n) {
    PointResult p;
    p.id = points_[n]->id;
    p.x = xa[n][0] * static_cast<float>(f.width - 1);
    p.y = xa[n][1] * static_cast<float>(f.height - 1);
    p.visibility = va[n];
    p.status = f.index >= points_[n]->query_frame ? PointStatus::Tracking : PointStatus::NotStarted;
    r.points.push_back(p);
  }
  std::sort(r.points.begin(), r.points.end(), [](const PointResult& a, const PointResult& b) { return a.id < b.id; });
  return r;
}

int64_t OnlineTracker::first_needed_frame() const {
  int64_t first = next_head_;
  if (length_known()) {
    const int64_t T = options_.stream_length;
    if (T < S_) return 0;
    const int64_t last_regular_head = ((T - S_) / K_) * K_;
    if (last_regular_head + S_ < T) first = std::min(first, T - S_);  // the shifted last window
  }
  return first;
}

void OnlineTracker::emit_ready(std::vector<FrameResult>& out, bool everything) {
  if (!everything && options_.mode == EmitMode::LowLatency) return;  // emitted by their first window
  const int64_t first_needed = first_needed_frame();
  for (auto& f : frames_) {
    if (f->emitted) continue;
    if (!everything && f->index >= first_needed) break;
    emit(*f, result_of(*f), out);
  }
}

// Every result leaves through here, in frame order, which the refinement needs.
void OnlineTracker::emit(Frame& f, FrameResult r, std::vector<FrameResult>& out) {
  f.emitted = true;
  // Support points are not the caller's; the late-query motion and the
  // re-acquisition read them as neighbours.
  const auto first_support = std::stable_partition(r.points.begin(), r.points.end(),
                                                   [](const PointResult& p) { return p.id < kFirstSupportId; });
  const std::vector<PointResult> support(first_support, r.points.end());
  r.points.erase(first_support, r.points.end());
  const double w1 = static_cast<double>(f.width - 1), h1 = static_cast<double>(f.height - 1);
  if (options_.subpixel_refinement && f.gray.defined()) {
    const auto t0 = Clock::now();
    std::vector<PointResult> model_points;
    if (f.gray_frame_size.defined()) model_points = r.points;
    refine(refinement_, f, f.gray, r);
    if (f.gray_frame_size.defined()) {
      // The same distance limit as at the model input, in this frame's
      // pixels, and from the model's position, not from the first result.
      const torch::Tensor large = f.gray_frame_size.to(torch::kFloat32).contiguous();
      const float scale = std::max(static_cast<float>(large.size(1)) / static_cast<float>(input_w_),
                                   static_cast<float>(large.size(0)) / static_cast<float>(input_h_));
      SubpixelRefinementOptions o = refinement_.options();
      o.max_shift *= scale;
      if (frame_size_refinement_.options().max_shift != o.max_shift) frame_size_refinement_ = SubpixelRefinement(o);
      refine(frame_size_refinement_, f, large, r, &model_points);
    }
    std::vector<int64_t> corrected;  // ids of the points these two stages moved
    if (options_.late_query_motion) follow_neighbours(f, r, support, corrected);
    const torch::Tensor& finest = f.gray_frame_size.defined() ? f.gray_frame_size : f.gray;
    if (options_.reacquisition) reacquire(f, finest, r, support, corrected);
    if (options_.correction_feedback && !corrected.empty()) feed_back(f, r, corrected);
    if (options_.visibility_check) check_visibility(f, finest, r);
    timings_.refinement_s += std::chrono::duration<double>(Clock::now() - t0).count();
  }
  f.gray = torch::Tensor();
  f.gray_frame_size = torch::Tensor();
  for (const PointResult& p : r.points)
    if (p.status == PointStatus::Tracking && std::isfinite(p.x) && std::isfinite(p.y))
      last_position_[p.id] = {std::clamp(p.x / w1, 0.0, 1.0), std::clamp(p.y / h1, 0.0, 1.0)};
  out.push_back(std::move(r));
}

// A refinement stage's view of the tracker's points: who they are, and the
// scale from a frame's pixels to those of the stage's image.
struct OnlineTracker::StagePixels {
  std::unordered_map<int64_t, const Point*> point_of;
  float to_x = 1, to_y = 1;  // frame pixels -> image pixels
  float w1 = 0, h1 = 0;      // the image's width and height less one: normalised -> image pixels
};

OnlineTracker::StagePixels OnlineTracker::stage_pixels(const Frame& f, const torch::Tensor& gray) const {
  StagePixels px;
  for (const auto& p : points_) px.point_of[p->id] = p.get();
  px.w1 = static_cast<float>(gray.size(1) - 1);
  px.h1 = static_cast<float>(gray.size(0) - 1);
  px.to_x = px.w1 / static_cast<float>(f.width - 1);
  px.to_y = px.h1 / static_cast<float>(f.height - 1);
  return px;
}

// The points of a stage that reads neighbours (MotionPoint, ReacquisitionPoint):
// r's tracking points, which it may change, then the support points as
// neighbours only; of[i] is r's point of points[i] (null: a support point).
template <typename StagePoint>
void OnlineTracker::neighbour_stage_points(const StagePixels& px, FrameResult& r, const std::vector<PointResult>& support,
                                           std::vector<StagePoint>& points, std::vector<PointResult*>& of) const {
  auto add = [&](const PointResult& p, PointResult* mine) {
    auto found = px.point_of.find(p.id);
    if (found == px.point_of.end() || p.status != PointStatus::Tracking) return;
    StagePoint q;
    q.id = p.id;
    q.x = p.x * px.to_x;
    q.y = p.y * px.to_y;
    q.visible = p.visibility > 0.5f;
    q.query_frame = found->second->query_frame;
    q.query_x = found->second->xn * px.w1;
    q.query_y = found->second->yn * px.h1;
    q.changeable = mine != nullptr;
    points.push_back(q);
    of.push_back(mine);
  };
  for (PointResult& p : r.points) add(p, &p);
  for (const PointResult& p : support) add(p, nullptr);
}

// Refines r's positions in the pixels of `gray` (the model input or the frame);
// `limit_from`, when given, holds the positions (r's order, frame pixels)
// that the distance limit is measured from.
void OnlineTracker::refine(SubpixelRefinement& refinement, const Frame& f, const torch::Tensor& gray,
                           FrameResult& r, const std::vector<PointResult>* limit_from) {
  const StagePixels px = stage_pixels(f, gray);
  const float to_x = px.to_x, to_y = px.to_y;
  std::vector<RefinementPoint> rp;
  for (size_t k = 0; k < r.points.size(); ++k) {
    const PointResult& p = r.points[k];
    auto found = px.point_of.find(p.id);
    if (found == px.point_of.end()) continue;
    RefinementPoint q;
    q.id = p.id;
    q.x = p.x * to_x;
    q.y = p.y * to_y;
    if (limit_from) {
      q.limit_x = (*limit_from)[k].x * to_x;
      q.limit_y = (*limit_from)[k].y * to_y;
    }
    q.visible = p.visibility > 0.5f;
    q.frames_since_query = f.index - found->second->query_frame;
    q.query_x = found->second->xn * px.w1;
    q.query_y = found->second->yn * px.h1;
    rp.push_back(q);
  }
  refinement.refine_frame(f.index, gray, rp);
  size_t i = 0;
  for (PointResult& p : r.points) {
    if (i == rp.size() || rp[i].id != p.id) continue;
    if (rp[i].refined) {
      p.x = rp[i].x / to_x;
      p.y = rp[i].y / to_y;
    }
    ++i;
  }
}

// The visibility check on r's final positions, in the pixels of `gray`.
void OnlineTracker::check_visibility(const Frame& f, const torch::Tensor& gray, FrameResult& r) {
  const StagePixels px = stage_pixels(f, gray);
  std::vector<VisibilityPoint> vp;
  std::vector<PointResult*> of;
  for (PointResult& p : r.points) {
    auto found = px.point_of.find(p.id);
    if (found == px.point_of.end() || p.status != PointStatus::Tracking) continue;
    VisibilityPoint q;
    q.id = p.id;
    q.x = p.x * px.to_x;
    q.y = p.y * px.to_y;
    q.visibility = p.visibility;
    q.frames_since_query = f.index - found->second->query_frame;
    q.query_x = found->second->xn * px.w1;
    q.query_y = found->second->yn * px.h1;
    vp.push_back(q);
    of.push_back(&p);
  }
  visibility_check_.check_frame(gray.to(torch::kFloat32).contiguous(), vp);
  for (size_t i = 0; i < vp.size(); ++i)
    if (vp[i].changed) of[i]->visibility = vp[i].visibility;
}

// Re-acquisition of r's points in the pixels of `gray` (where the refinement
// ended); support points are neighbours only.
void OnlineTracker::reacquire(const Frame& f, const torch::Tensor& gray, FrameResult& r,
                              const std::vector<PointResult>& support, std::vector<int64_t>& corrected) {
  const StagePixels px = stage_pixels(f, gray);
  std::vector<ReacquisitionPoint> rp;
  std::vector<PointResult*> of;
  neighbour_stage_points(px, r, support, rp, of);
  reacquisition_.track_frame(f.index, gray.to(torch::kFloat32).contiguous(), rp);
  for (size_t i = 0; i < rp.size(); ++i)
    if (rp[i].reacquired) {
      of[i]->x = rp[i].x / px.to_x;
      of[i]->y = rp[i].y / px.to_y;
      corrected.push_back(rp[i].id);
    }
}

// The corrected positions become the model's own: the location of each
// corrected point in the frames its next windows decode again and in the
// copy-forward for the frames to come, and its content set back to its query
// content there (the content it has gathered since is that of whatever it
// was carried away with). The model then tracks on from where the point is.
void OnlineTracker::feed_back(const Frame& f, const FrameResult& r, std::vector<int64_t> ids) {
  std::sort(ids.begin(), ids.end());
  ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
  std::unordered_map<int64_t, int64_t> column;
  for (size_t n = 0; n < points_.size(); ++n) column[points_[n]->id] = static_cast<int64_t>(n);
  const double w1 = static_cast<double>(f.width - 1), h1 = static_cast<double>(f.height - 1);
  std::vector<int64_t> cols;
  std::vector<float> xy;
  std::vector<torch::Tensor> contents;
  for (const PointResult& p : r.points) {  // in id order, as ids
    if (!std::binary_search(ids.begin(), ids.end(), p.id) || !std::isfinite(p.x) || !std::isfinite(p.y)) continue;
    auto c = column.find(p.id);
    if (c == column.end()) continue;
    cols.push_back(c->second);
    xy.push_back(static_cast<float>(std::clamp(p.x / w1, 0.0, 1.0)));
    xy.push_back(static_cast<float>(std::clamp(p.y / h1, 0.0, 1.0)));
    contents.push_back(points_[c->second]->initial_content);
  }
  if (cols.empty()) return;
  const int64_t K = static_cast<int64_t>(cols.size());
  const auto dev = options_.device;
  const auto idx = torch::tensor(cols, torch::kLong).to(dev);
  const auto logits = inverse_sigmoid(torch::tensor(xy, torch::kFloat32).view({1, K, 2}).to(dev)).expand({D_, K, 2});
  const auto content = torch::stack(contents, 0).to(dev);
  using torch::indexing::Slice;
  auto overwrite = [&](torch::Tensor& loc, torch::Tensor& c) {
    loc.index_put_({Slice(), idx, Slice(0, 2)}, logits);
    c.index_put_({idx}, content);
  };
  const int64_t first_needed = first_needed_frame();
  for (auto& g : frames_)
    if (g->index > f.index && g->index >= first_needed) overwrite(g->loc, g->content);
  overwrite(carry_loc_, carry_content_);
}

// Late queries' neighbour motion on r's (refined) positions, at the model
// input; support points are neighbours only.
void OnlineTracker::follow_neighbours(const Frame& f, FrameResult& r, const std::vector<PointResult>& support,
                                     std::vector<int64_t>& corrected) {
  const StagePixels px = stage_pixels(f, f.gray);
  std::vector<MotionPoint> mp;
  std::vector<PointResult*> of;
  neighbour_stage_points(px, r, support, mp, of);
  late_query_motion_.track_frame(f.index, f.gray.to(torch::kFloat32).contiguous(), mp);
  for (size_t i = 0; i < mp.size(); ++i)
    if (mp[i].replaced) {
      of[i]->x = mp[i].x / px.to_x;
      of[i]->y = mp[i].y / px.to_y;
      corrected.push_back(mp[i].id);
    }
}

void OnlineTracker::release_unneeded() {
  const int64_t first_needed = first_needed_frame();
  while (!frames_.empty() && frames_.front()->emitted && frames_.front()->index < first_needed) frames_.pop_front();
}

ClipTracks track_clip_online(TaptrModel& model, const torch::Tensor& video, const torch::Tensor& queries,
                             const ClipOptions& options) {
  torch::InferenceMode inference;
  if (video.dim() != 4 || video.size(3) != 3 || video.scalar_type() != torch::kUInt8)
    throw Error("video must be uint8 [T, H, W, 3] RGB");
  const int64_t T = video.size(0), H = video.size(1), W = video.size(2), N = queries.size(0);
  validate_queries(queries, T, H, W, "queries");
  OnlineOptions o;
  o.stream_length = options.live ? -1 : T;
  o.content_padding_gap = options.live_content_padding_gap;
  o.mode = options.low_latency ? EmitMode::LowLatency : EmitMode::Final;
  o.official_hw_swap = options.offline.official_hw_swap;
  o.device = options.device;
  o.subpixel_refinement = options.subpixel_refinement;
  o.subpixel_refinement_at_frame_size = options.subpixel_refinement_at_frame_size;
  o.subpixel_refinement_recovery = options.subpixel_refinement_recovery;
  o.subpixel_refinement_still_hold = options.subpixel_refinement_still_hold;
  o.late_query_motion = options.late_query_motion;
  o.reacquisition = options.reacquisition;
  o.correction_feedback = options.correction_feedback;
  o.visibility_check = options.visibility_check;
  o.support_points = options.support_points;
  if (options.input_height < 0 || options.input_width < 0) {
    o.input_height = H;
    o.input_width = W;
  } else {
    o.input_height = options.input_height;
    o.input_width = options.input_width;
  }
  OnlineTracker tracker(model, o);
  auto q = queries.to(torch::kFloat32).contiguous();
  std::vector<std::vector<int64_t>> by_frame(T);
  for (int64_t n = 0; n < N; ++n) by_frame[static_cast<int64_t>(std::llround(q[n][0].item<double>()))].push_back(n);
  std::map<int64_t, int64_t> row_of_id;
  ClipTracks out;
  out.tracks = torch::zeros({N, T, 2});
  out.visibility = torch::zeros({N, T});
  auto tracks = out.tracks.accessor<float, 3>();
  auto vis = out.visibility.accessor<float, 2>();
  std::vector<bool> reported(static_cast<size_t>(N * T), false);
  auto collect = [&](const std::vector<FrameResult>& results) {
    for (const auto& r : results)
      for (const auto& p : r.points) {
        const int64_t n = row_of_id.at(p.id);
        tracks[n][r.index][0] = p.x;
        tracks[n][r.index][1] = p.y;
        vis[n][r.index] = p.visibility;
        reported[n * T + r.index] = true;
      }
  };
  for (int64_t t = 0; t < T; ++t) {
    // Each point joins just before its query frame: exactly as if given at the start.
    for (int64_t n : by_frame[t]) {
      tracker.add_point_with_id(n, t, q[n][1].item<double>(), q[n][2].item<double>(), W, H);
      row_of_id[n] = n;
    }
    collect(tracker.push(video[t], t));
  }
  collect(tracker.finish());
  // Frames before a point joined hold its query (as in the offline path).
  for (int64_t n = 0; n < N; ++n)
    for (int64_t t = 0; t < T; ++t)
      if (!reported[n * T + t]) {
        tracks[n][t][0] = q[n][1].item<float>();
        tracks[n][t][1] = q[n][2].item<float>();
        vis[n][t] = 0;
      }
  auto before_query = torch::arange(T).unsqueeze(0) < q.select(1, 0).round().to(torch::kLong).unsqueeze(1);
  out.occluded = ((out.visibility <= 0.5) | before_query).to(torch::kUInt8);
  return out;
}

ClipTracks track_clip_bidirectional(TaptrModel& model, const torch::Tensor& video, const torch::Tensor& queries,
                                    const ClipOptions& options) {
  torch::InferenceMode inference;
  ClipTracks fwd = track_clip_online(model, video, queries, options);
  const int64_t T = video.size(0);
  auto reversed_queries = queries.to(torch::kFloat32).clone();
  reversed_queries.select(1, 0).copy_((T - 1) - reversed_queries.select(1, 0));
  ClipTracks bwd = track_clip_online(model, video.flip({0}).contiguous(), reversed_queries, options);
  auto before = (torch::arange(T).unsqueeze(0) < queries.select(1, 0).round().to(torch::kLong).unsqueeze(1));  // [N, T]
  ClipTracks out;
  out.tracks = torch::where(before.unsqueeze(-1), bwd.tracks.flip({1}), fwd.tracks).contiguous();
  out.visibility = torch::where(before, bwd.visibility.flip({1}), fwd.visibility).contiguous();
  out.occluded = (out.visibility <= 0.5).to(torch::kUInt8);
  return out;
}

}  // namespace taptr
