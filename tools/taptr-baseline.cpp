// taptr-baseline: classical point trackers (pyramidal Lucas-Kanade, DIS
// dense-flow chaining) writing the same prediction files as taptr-track, so
// that taptr-eval scores them the same way.
//
//   taptr-baseline --method lk|dis|static --clip CLIP --out PRED [--threads N] [--fb-threshold PX]
//                  [--min-similarity S]
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "cli_common.h"
#include "taptr/io/safetensors.h"
#include "taptr/io/tap_clip.h"

namespace {

const char* kUsage =
    "Usage: taptr-baseline --method lk|dis|static --clip CLIP --out PRED [--threads N] [--fb-threshold PX]\n"
    "                      [--min-similarity S]\n"
    "\n"
    "Tracks every query point of a TAP clip forward from its query frame with a classical\n"
    "method, and writes the same prediction file as taptr-track.\n"
    "\n"
    "  --method M          lk: pyramidal Lucas-Kanade (window 21x21, 3 pyramid levels) per frame\n"
    "                      pair; dis: OpenCV DIS dense optical flow (preset MEDIUM) per frame pair,\n"
    "                      sampled bilinearly at each point and chained; static: every point\n"
    "                      stays at its query position, visible (what a tracker must beat)\n"
    "  --clip CLIP         TAP clip: video uint8 [T,H,W,3] RGB, queries float32 [N,3] rows (t, x, y)\n"
    "                      in pixels, pixel centres at integer coordinates; or a directory of clips\n"
    "  --out PRED          written atomically: tracks float32 [N,T,2], visibility float32 [N,T]\n"
    "                      (0 or 1), occluded uint8 [N,T]; a directory (created if missing) when\n"
    "                      CLIP is one, one file per clip under the same name\n"
    "  --threads N         CPU threads (default: all cores)\n"
    "  --fb-threshold PX   forward-backward error in pixels above which a point is occluded (1.5)\n"
    "  --min-similarity S  normalised cross-correlation of the 15x15 grey patches at the new\n"
    "                      position and where the point was last visible, below which a point is\n"
    "                      occluded (0.5; -1 turns the check off)\n"
    "  --help              this text\n"
    "\n"
    "Each step maps a point to the next frame and back again. It is occluded in that frame, and\n"
    "keeps its last visible position, if the round trip misses its start by more than\n"
    "--fb-threshold, if the patch there does not look like the point (--min-similarity), or if\n"
    "it leaves the frame. lk then keeps matching from the frame where the point was last\n"
    "visible; dis keeps chaining the flow from the kept position. Frames before a query frame get\n"
    "the query position and are occluded (forward tracking only: 'first' mode).\n"
    "On bad input the exit status is 1 with a one-line reason, and nothing is written.\n";

enum class Method { LK, DIS, Static };

struct Args {
  std::string method_name, clip, out;
  Method method = Method::LK;
  int64_t threads = 0;
  double fb_threshold = 1.5;
  double min_similarity = 0.5;
};

Args parse_args(int argc, char** argv) {
  Args a;
  taptr_cli::parse_flags(argc, argv, kUsage, [&](const std::string& f, const taptr_cli::FlagValue& value) {
    if (f == "--method") a.method_name = value();
    else if (f == "--clip") a.clip = value();
    else if (f == "--out") a.out = value();
    else if (f == "--threads") a.threads = taptr_cli::parse_int(f, value(), 1, 1024);
    else if (f == "--fb-threshold") a.fb_threshold = taptr_cli::parse_number(f, value(), 0, 1e6);
    else if (f == "--min-similarity") a.min_similarity = taptr_cli::parse_number(f, value(), -1, 1);
    else return false;
    return true;
  });
  if (a.method_name.empty()) throw taptr::Error("--method is required: lk, dis or static (see --help)");
  if (a.method_name == "lk") a.method = Method::LK;
  else if (a.method_name == "dis") a.method = Method::DIS;
  else if (a.method_name == "static") a.method = Method::Static;
  else throw taptr::Error("--method expects lk, dis or static, got \"" + a.method_name + "\"");
  if (a.clip.empty()) throw taptr::Error("--clip is required (see --help)");
  if (a.out.empty()) throw taptr::Error("--out is required (see --help)");
  return a;
}

// Lucas-Kanade settings (OpenCV's defaults, which the TAP-Vid literature uses too).
const cv::Size kLkWindow(21, 21);
const int kLkLevels = 3;
const cv::TermCriteria kLkCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 30, 0.01);

struct Prediction {
  torch::Tensor tracks, visibility, occluded;
};

struct PointState {
  cv::Point2f pos;       // current output position
  int last_visible = 0;  // frame where the point was last visible
  cv::Point2f last_pos;  // its position there
  bool visible = true;
};

bool inside(const cv::Point2f& p, int W, int H) {
  return p.x >= 0.f && p.x <= static_cast<float>(W - 1) && p.y >= 0.f && p.y <= static_cast<float>(H - 1);
}

float distance(const cv::Point2f& a, const cv::Point2f& b) {
  const float dx = a.x - b.x, dy = a.y - b.y;
  return std::sqrt(dx * dx + dy * dy);
}

// Flow (CV_32FC2) at p, bilinear, coordinates clamped to the frame.
cv::Point2f sample_flow(const cv::Mat& flow, cv::Point2f p) {
  const int W = flow.cols, H = flow.rows;
  const float x = std::min(std::max(p.x, 0.f), static_cast<float>(W - 1));
  const float y = std::min(std::max(p.y, 0.f), static_cast<float>(H - 1));
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  const int x1 = std::min(x0 + 1, W - 1), y1 = std::min(y0 + 1, H - 1);
  const float ax = x - x0, ay = y - y0;
  const auto& f00 = flow.at<cv::Vec2f>(y0, x0);
  const auto& f01 = flow.at<cv::Vec2f>(y0, x1);
  const auto& f10 = flow.at<cv::Vec2f>(y1, x0);
  const auto& f11 = flow.at<cv::Vec2f>(y1, x1);
  cv::Point2f out;
  for (int c = 0; c < 2; ++c) {
    const float top = f00[c] * (1 - ax) + f01[c] * ax, bottom = f10[c] * (1 - ax) + f11[c] * ax;
    (c == 0 ? out.x : out.y) = top * (1 - ay) + bottom * ay;
  }
  return out;
}

// Appearance check: zero-mean normalised cross-correlation of the 15x15 grey
// patches around a in frame fa and b in frame fb (sub-pixel, border
// replicated). The round trip alone misses a point that slides onto a
// textured occluder when both directions settle on the occluder. Two flat
// patches count as similar when their brightness agrees; a flat and a
// textured one do not.
const int kPatch = 15;

double similarity(const cv::Mat& fa, cv::Point2f a, const cv::Mat& fb, cv::Point2f b) {
  cv::Mat pa, pb;
  cv::getRectSubPix(fa, cv::Size(kPatch, kPatch), a, pa, CV_32F);
  cv::getRectSubPix(fb, cv::Size(kPatch, kPatch), b, pb, CV_32F);
  cv::Scalar ma, sa, mb, sb;
  cv::meanStdDev(pa, ma, sa);
  cv::meanStdDev(pb, mb, sb);
  const double kFlat = 2.0;  // grey levels
  if (sa[0] < kFlat && sb[0] < kFlat) return std::abs(ma[0] - mb[0]) <= 16 ? 1.0 : 0.0;
  if (sa[0] < kFlat || sb[0] < kFlat) return 0.0;
  cv::Mat za = pa - ma[0], zb = pb - mb[0];
  return cv::mean(za.mul(zb))[0] / (sa[0] * sb[0]);
}

class Tracker {
 public:
  Tracker(const taptr::TapClip& clip, Method method, float fb_threshold, double min_similarity)
      : method_(method), fb_(fb_threshold), min_sim_(min_similarity) {
    const int64_t T = clip.video.size(0);
    H_ = static_cast<int>(clip.video.size(1));
    W_ = static_cast<int>(clip.video.size(2));
    auto video = clip.video.contiguous();
    for (int64_t t = 0; t < T; ++t) {
      cv::Mat rgb(H_, W_, CV_8UC3, video[t].data_ptr<uint8_t>());
      cv::Mat gray;
      cv::cvtColor(rgb, gray, cv::COLOR_RGB2GRAY);
      gray_.push_back(gray);
    }
    if (method_ == Method::DIS) dis_ = cv::DISOpticalFlow::create(cv::DISOpticalFlow::PRESET_MEDIUM);
  }

  Prediction run(const torch::Tensor& queries) {
    const int64_t T = static_cast<int64_t>(gray_.size()), N = queries.size(0);
    auto q = queries.to(torch::kFloat32).contiguous();
    auto qa = q.accessor<float, 2>();
    Prediction p;
    p.tracks = torch::empty({N, T, 2}, torch::kFloat32);
    p.occluded = torch::ones({N, T}, torch::kUInt8);
    auto tr = p.tracks.accessor<float, 3>();
    auto occ = p.occluded.accessor<uint8_t, 2>();

    std::vector<int> qt(N);
    std::vector<PointState> state(N);
    for (int64_t n = 0; n < N; ++n) {
      qt[n] = static_cast<int>(qa[n][0]);
      const cv::Point2f start(qa[n][1], qa[n][2]);
      state[n] = {start, qt[n], start, true};
      // Before the query frame: the query position, occluded ('first' mode ignores these frames).
      for (int64_t t = 0; t <= qt[n]; ++t) {
        tr[n][t][0] = start.x;
        tr[n][t][1] = start.y;
      }
      occ[n][qt[n]] = 0;
    }

    for (int t = 0; t + 1 < T; ++t) {
      std::vector<int> active;
      for (int64_t n = 0; n < N; ++n)
        if (qt[n] <= t) active.push_back(static_cast<int>(n));
      if (active.empty()) continue;
      if (method_ == Method::LK) step_lk(t, active, state);
      else if (method_ == Method::DIS) step_dis(t, active, state);
      // Static: the state keeps the query position, visible.
      for (int n : active) {
        tr[n][t + 1][0] = state[n].pos.x;
        tr[n][t + 1][1] = state[n].pos.y;
        occ[n][t + 1] = state[n].visible ? 0 : 1;
      }
    }
    p.visibility = (1 - p.occluded.to(torch::kFloat32)).contiguous();
    return p;
  }

 private:
  bool looks_alike(const cv::Mat& fa, cv::Point2f a, const cv::Mat& fb, cv::Point2f b) const {
    return min_sim_ <= -1 || similarity(fa, a, fb, b) >= min_sim_;
  }

  void accept(PointState& s, const cv::Point2f& p, int frame) {
    s.pos = s.last_pos = p;
    s.last_visible = frame;
    s.visible = true;
  }

  void reject(PointState& s) {
    s.pos = s.last_pos;
    s.visible = false;
  }

  // Every active point is matched from the frame where it was last visible
  // (the previous frame unless it is occluded), so that a point re-appears
  // where its old appearance is found again, not where the occluder went.
  void step_lk(int t, const std::vector<int>& active, std::vector<PointState>& state) {
    std::map<int, std::vector<int>> by_source;
    for (int n : active) by_source[state[n].last_visible].push_back(n);
    for (const auto& group : by_source) {
      const cv::Mat& from = gray_[group.first];
      const cv::Mat& to = gray_[t + 1];
      std::vector<cv::Point2f> start, fwd, back;
      for (int n : group.second) start.push_back(state[n].last_pos);
      std::vector<uchar> st_f, st_b;
      std::vector<float> err;
      cv::calcOpticalFlowPyrLK(from, to, start, fwd, st_f, err, kLkWindow, kLkLevels, kLkCriteria);
      cv::calcOpticalFlowPyrLK(to, from, fwd, back, st_b, err, kLkWindow, kLkLevels, kLkCriteria);
      for (size_t i = 0; i < group.second.size(); ++i) {
        PointState& s = state[group.second[i]];
        const bool ok = st_f[i] && st_b[i] && inside(fwd[i], W_, H_) && distance(back[i], start[i]) <= fb_ &&
                        looks_alike(from, start[i], to, fwd[i]);
        if (ok) accept(s, fwd[i], t + 1);
        else reject(s);
      }
    }
  }

  // Flow t -> t+1 and back, computed once per frame pair; each point moves by
  // the forward flow at its current (while occluded: kept) position, is
  // checked with the backward flow at the arrival, and its patch there is
  // compared with the one where it was last visible.
  void step_dis(int t, const std::vector<int>& active, std::vector<PointState>& state) {
    cv::Mat fw, bw;
    dis_->calc(gray_[t], gray_[t + 1], fw);
    dis_->calc(gray_[t + 1], gray_[t], bw);
    for (int n : active) {
      PointState& s = state[n];
      const cv::Point2f from = s.pos;
      const cv::Point2f to = from + sample_flow(fw, from);
      const bool in = inside(to, W_, H_);
      const cv::Point2f back = to + sample_flow(bw, to);
      if (in && distance(back, from) <= fb_ && looks_alike(gray_[s.last_visible], s.last_pos, gray_[t + 1], to))
        accept(s, to, t + 1);
      else reject(s);
    }
  }

  Method method_;
  float fb_;
  double min_sim_;
  int H_ = 0, W_ = 0;
  std::vector<cv::Mat> gray_;
  cv::Ptr<cv::DISOpticalFlow> dis_;
};

const std::string kExt = ".safetensors";

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

bool is_dir(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}

bool exists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

struct Job {
  std::string clip, out;
};

std::vector<Job> plan_jobs(const Args& a) {
  if (!exists(a.clip)) throw taptr::Error(a.clip + ": cannot open (--clip): " + std::strerror(ENOENT));
  std::error_code ec;
  if (!is_dir(a.clip)) {
    if (is_dir(a.out)) throw taptr::Error("--out " + a.out + " is a directory but --clip " + a.clip + " is a file");
    if (exists(a.out) && std::filesystem::equivalent(a.clip, a.out, ec))
      throw taptr::Error("--out " + a.out + " is the clip itself");
    return {{a.clip, a.out}};
  }
  if (exists(a.out) && !is_dir(a.out))
    throw taptr::Error("--clip " + a.clip + " is a directory but --out " + a.out + " is not");
  if (exists(a.out) && std::filesystem::equivalent(a.clip, a.out, ec))
    throw taptr::Error("--out " + a.out + " is the clip directory itself");
  std::vector<std::string> names;
  for (std::filesystem::directory_iterator it(a.clip, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string n = it->path().filename().string();
    if (ends_with(n, kExt) && n.size() > kExt.size()) names.push_back(n);
  }
  if (ec) throw taptr::Error(a.clip + ": cannot list: " + ec.message());
  if (names.empty()) throw taptr::Error(a.clip + ": no *.safetensors files in the clip directory");
  std::sort(names.begin(), names.end());
  std::vector<Job> jobs;
  for (const auto& n : names) jobs.push_back({a.clip + "/" + n, a.out + "/" + n});
  return jobs;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const Args args = parse_args(argc, argv);
    taptr_cli::set_threads(args.threads);
    cv::setNumThreads(args.threads > 0 ? static_cast<int>(args.threads) : -1);
    const std::vector<Job> jobs = plan_jobs(args);

    // All clips are tracked before anything is written, so a bad clip leaves no output.
    struct Done {
      Prediction pred;
      int64_t frames, points;
      double secs;
    };
    std::vector<Done> done;
    for (const auto& job : jobs) {
      taptr::TapClip clip = taptr::read_tap_clip(job.clip);
      auto t0 = std::chrono::steady_clock::now();
      Tracker tracker(clip, args.method, static_cast<float>(args.fb_threshold), args.min_similarity);
      Prediction pred = tracker.run(clip.queries);
      const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      done.push_back({pred, clip.video.size(0), clip.queries.size(0), secs});
    }

    bool made_dir = false;
    if (is_dir(args.clip) && !exists(args.out)) {
      if (::mkdir(args.out.c_str(), 0755) != 0) {
        const int err = errno;
        throw taptr::Error(args.out + ": cannot create the output directory: " + std::strerror(err));
      }
      made_dir = true;
    }
    std::map<std::string, std::string> meta;
    meta["taptr.baseline"] = args.method_name;
    char params[160];
    if (args.method == Method::LK)
      std::snprintf(params, sizeof params, "window=%dx%d levels=%d fb_threshold=%g min_similarity=%g",
                    kLkWindow.width, kLkWindow.height, kLkLevels, args.fb_threshold, args.min_similarity);
    else if (args.method == Method::Static)
      std::snprintf(params, sizeof params, "none");
    else
      std::snprintf(params, sizeof params, "preset=medium fb_threshold=%g min_similarity=%g", args.fb_threshold,
                    args.min_similarity);
    meta["taptr.baseline.params"] = params;
    size_t written = 0;
    try {
      for (; written < jobs.size(); ++written) {
        meta["taptr.clip"] = jobs[written].clip;
        const Prediction& p = done[written].pred;
        taptr::write_safetensors(jobs[written].out,
                                 {{"tracks", p.tracks}, {"visibility", p.visibility}, {"occluded", p.occluded}}, meta);
      }
    } catch (...) {
      // A failed write (disk full) takes back the files of this run.
      for (size_t i = 0; i < written; ++i) std::remove(jobs[i].out.c_str());
      if (made_dir) ::rmdir(args.out.c_str());
      throw;
    }
    for (size_t i = 0; i < jobs.size(); ++i)
      std::fprintf(stderr, "taptr-baseline: %s, %lld frames, %lld points, %.2f s -> %s\n", args.method_name.c_str(),
                   static_cast<long long>(done[i].frames), static_cast<long long>(done[i].points), done[i].secs,
                   jobs[i].out.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "taptr-baseline: error: %s\n", taptr_cli::one_line(e.what()).c_str());
    return 1;
  }
}
