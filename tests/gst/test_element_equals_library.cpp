// The taptr element computes what the library computes: its tracks, from
// every source of points (points, grid-size/grid-region, query-file,
// add-point at a frame), equal those of the online tracker fed the same
// frames and queries as a live stream (taptr-track --live). At the model size
// in RGB and BGRx they agree to rounding; through I420 and NV12, and from
// another frame size, the element converts the frames itself (GstVideoConverter)
// and the library gets the RGB frames: there the tracks agree within the
// bounds below, set from the conversion error measured here.
// LibTorch before gstcheck.h, whose fail() macro breaks the standard headers.
#include <torch/torch.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "frame_converter.h"
#include "taptr/io/model_file.h"
#include "taptr/synthetic/video.h"
#include "taptr/tracking/frame_preprocessing.h"
#include "taptr/tracking/online_tracker.h"

#include <gst/check/gstcheck.h>
#include <gst/check/gstharness.h>
#include <gst/video/video.h>

#include "gsttaptrmeta.h"

namespace {

constexpr int kModel = 256;  // the default model's input size
constexpr int kFrames = 28;

std::string scratch() {
  const char* s = std::getenv("TAPTR_TEST_SCRATCH");
  std::string dir = std::string(s ? s : "/tmp") + "/element-equals-library";
  g_mkdir_with_parents(dir.c_str(), 0755);
  return dir;
}

std::string model_path() {
  const char* m = std::getenv("TAPTR_DEFAULT_MODEL");
  return m ? m : taptr::default_model_path();
}

// A clip of the training generator at width x height (RGB, uint8 [T, H, W, 3]).
torch::Tensor clip(int width, int height) {
  taptr::SyntheticVideoOptions o;
  o.frames = kFrames;
  o.width = width;
  o.height = height;
  o.points = 8;
  return taptr::generate_synthetic_video(o, 11).video;
}

struct Query {
  uint32_t id;
  int64_t frame;
  double x, y;
  bool signalled = false;  // by add-point while running (else configured before the first frame)
};

// Where the points come from, and the queries they make (pixels of frame 0), in id order.
struct PointSources {
  std::string points, grid_region, query_file;
  unsigned grid_size = 0;
  std::map<int64_t, std::pair<double, double>> add_at;  // add-point before frame t
  std::vector<Query> queries;
};

PointSources sources(int width, int height) {
  PointSources s;
  const double sx = (width - 1) / 255.0, sy = (height - 1) / 255.0;
  auto px = [&](double x) { return x * sx; };
  auto py = [&](double y) { return y * sy; };
  char buf[256];
  std::snprintf(buf, sizeof buf, "%.3f,%.3f;19:%.3f,%.3f", px(40), py(60), px(200), py(180));
  s.points = buf;
  // Parse back what was written, so that the library gets the same numbers.
  double a, b, c, d;
  std::sscanf(buf, "%lf,%lf;19:%lf,%lf", &a, &b, &c, &d);
  s.queries = {{0, 0, a, b}, {1, 19, c, d}};
  s.grid_size = 3;
  const int rx = width / 4, ry = height / 5, rw = width / 2, rh = height / 2;
  s.grid_region = std::to_string(rx) + "," + std::to_string(ry) + "," + std::to_string(rw) + "," + std::to_string(rh);
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k)  // cell centres, pixel i covering [i - 0.5, i + 0.5]
      s.queries.push_back({static_cast<uint32_t>(2 + 3 * r + k), 0, rx - 0.5 + (k + 0.5) * rw / 3.0,
                           ry - 0.5 + (r + 0.5) * rh / 3.0});
  s.query_file = scratch() + "/queries-" + std::to_string(width) + "x" + std::to_string(height) + ".csv";
  FILE* f = std::fopen(s.query_file.c_str(), "w");
  std::fprintf(f, "t,x,y\n");
  const double rows[][3] = {{0, 128, 128}, {20, 60, 200}, {21, 180, 40}, {22, 220, 220}, {5, 100, 30}};
  uint32_t id = 11;
  for (const auto& r : rows) {
    std::snprintf(buf, sizeof buf, "%.3f,%.3f", px(r[1]), py(r[2]));
    std::sscanf(buf, "%lf,%lf", &a, &b);
    std::fprintf(f, "%d,%s\n", static_cast<int>(r[0]), buf);
    s.queries.push_back({id++, static_cast<int64_t>(r[0]), a, b});
  }
  std::fclose(f);
  s.add_at[10] = {px(90), py(150)};
  s.add_at[23] = {px(30), py(230)};
  for (const auto& [t, xy] : s.add_at) s.queries.push_back({id++, t, xy.first, xy.second, true});
  return s;
}

// (frame, id) -> x, y, visibility
using Tracks = std::map<std::pair<int64_t, uint32_t>, std::array<float, 3>>;

// The clip's frames as buffers in `format` at their size.
std::vector<GstBuffer*> buffers(const torch::Tensor& video, const char* format) {
  const int T = static_cast<int>(video.size(0)), H = static_cast<int>(video.size(1)), W = static_cast<int>(video.size(2));
  GstVideoInfo rgb_info, info;
  gst_video_info_set_format(&rgb_info, GST_VIDEO_FORMAT_RGB, W, H);
  gst_video_info_set_format(&info, gst_video_format_from_string(format), W, H);
  GstVideoConverter* to_format = gst_video_converter_new(&rgb_info, &info, nullptr);
  fail_unless(to_format != nullptr);
  std::vector<GstBuffer*> out;
  for (int t = 0; t < T; ++t) {
    torch::Tensor frame = video[t].contiguous();
    GstBuffer* rgb = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(&rgb_info), nullptr);
    GstVideoFrame vf;
    fail_unless(gst_video_frame_map(&vf, &rgb_info, rgb, GST_MAP_WRITE));
    for (int y = 0; y < H; ++y)
      std::memcpy(static_cast<guint8*>(GST_VIDEO_FRAME_PLANE_DATA(&vf, 0)) + y * GST_VIDEO_FRAME_PLANE_STRIDE(&vf, 0),
                  frame.data_ptr<uint8_t>() + y * W * 3, W * 3);
    gst_video_frame_unmap(&vf);
    GstBuffer* buf = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(&info), nullptr);
    GstVideoFrame in, outf;
    fail_unless(gst_video_frame_map(&in, &rgb_info, rgb, GST_MAP_READ));
    fail_unless(gst_video_frame_map(&outf, &info, buf, GST_MAP_WRITE));
    gst_video_converter_frame(to_format, &in, &outf);
    gst_video_frame_unmap(&outf);
    gst_video_frame_unmap(&in);
    gst_buffer_unref(rgb);
    GST_BUFFER_PTS(buf) = t * GST_SECOND / 30;
    GST_BUFFER_DURATION(buf) = GST_SECOND / 30;
    out.push_back(buf);
  }
  gst_video_converter_free(to_format);
  return out;
}

GstVideoInfo info_of(const char* format, int width, int height) {
  GstVideoInfo info;
  gst_video_info_set_format(&info, gst_video_format_from_string(format), width, height);
  GST_VIDEO_INFO_FPS_N(&info) = 30;
  GST_VIDEO_INFO_FPS_D(&info) = 1;
  return info;
}

// The buffers through the element.
// The refinement's parts that a test may turn off (the element's properties).
struct Refinements {
  bool late_query_motion = true;
  bool visibility_check = true;
  bool reacquisition = true;
  bool correction_feedback = true;
};

Tracks run_element(const std::vector<GstBuffer*>& frames, const GstVideoInfo& info, const PointSources& src,
                   Refinements parts = {}) {
  GstElement* e = gst_element_factory_make("taptr", nullptr);
  fail_unless(e != nullptr, "no taptr element (GST_PLUGIN_PATH?)");
  g_object_set(e, "model", model_path().c_str(), "device", "cpu", "threads", 1, "points", src.points.c_str(),
               "grid-size", src.grid_size, "grid-region", src.grid_region.c_str(), "query-file",
               src.query_file.c_str(), nullptr);
  if (!parts.late_query_motion) g_object_set(e, "late-query-motion", FALSE, nullptr);
  if (!parts.visibility_check) g_object_set(e, "visibility-check", FALSE, nullptr);
  if (!parts.reacquisition) g_object_set(e, "reacquisition", FALSE, nullptr);
  if (!parts.correction_feedback) g_object_set(e, "correction-feedback", FALSE, nullptr);
  GstHarness* h = gst_harness_new_with_element(e, "sink", "src");
  GstCaps* caps = gst_video_info_to_caps(&info);
  gst_harness_set_src_caps(h, caps);
  Tracks out;
  auto collect = [&]() {
    while (GstBuffer* b = gst_harness_try_pull(h)) {
      GstTaptrPointsMeta* m = gst_buffer_get_taptr_points_meta(b);
      fail_unless(m != nullptr, "a buffer left without points");
      for (guint k = 0; k < gst_taptr_points_meta_get_n_points(m); ++k) {
        GstTaptrPoint p;
        fail_unless(gst_taptr_points_meta_get_point(m, k, &p));
        if (p.status == GST_TAPTR_POINT_STATUS_TRACKING)
          out[std::make_pair(static_cast<int64_t>(m->frame_index), p.id)] = {p.x, p.y, p.visibility};
      }
      gst_buffer_unref(b);
    }
  };
  for (size_t t = 0; t < frames.size(); ++t) {
    auto it = src.add_at.find(static_cast<int64_t>(t));
    if (it != src.add_at.end()) {
      gint id = -1;
      g_signal_emit_by_name(e, "add-point", it->second.first, it->second.second, &id);
      fail_unless(id >= 0);
    }
    fail_unless_equals_int(gst_harness_push(h, gst_buffer_ref(frames[t])), GST_FLOW_OK);
    collect();
  }
  fail_unless(gst_harness_push_event(h, gst_event_new_eos()));
  collect();
  gst_harness_teardown(h);
  return out;
}

taptr::TaptrModel& model() {
  static taptr::TaptrModel m = taptr::load_model_file(model_path());
  return m;
}

// The online tracker as a live stream, with the element's ids: the points
// the element is configured with given before the first frame (as it gives
// them, which decides how many support points fill up to the default), the
// signalled ones before their query frame. frame(t) gives frame t and its
// detail image; positions come back in pixels of frame_w x frame_h.
template <typename FrameOf>
Tracks run_library(int64_t T, int frame_w, int frame_h, const PointSources& src, FrameOf frame,
                   Refinements parts = {}) {
  taptr::OnlineOptions o;
  o.subpixel_refinement = true;  // the element's defaults
  o.support_points = 256;
  o.late_query_motion = parts.late_query_motion;
  o.visibility_check = parts.visibility_check;
  o.reacquisition = parts.reacquisition;
  o.correction_feedback = parts.correction_feedback;
  taptr::OnlineTracker tracker(model(), o);
  Tracks out;
  auto collect = [&](const std::vector<taptr::FrameResult>& results) {
    for (const auto& r : results)
      for (const auto& p : r.points)
        if (p.status == taptr::PointStatus::Tracking) {
          const float sx = static_cast<float>(frame_w - 1) / static_cast<float>(r.width - 1);
          const float sy = static_cast<float>(frame_h - 1) / static_cast<float>(r.height - 1);
          out[std::make_pair(r.index, static_cast<uint32_t>(p.id))] = {p.x * sx, p.y * sy, p.visibility};
        }
  };
  for (int64_t t = 0; t < T; ++t) {
    const auto [rgb, detail] = frame(t);
    const double sx = (rgb.size(1) - 1.0) / (frame_w - 1), sy = (rgb.size(0) - 1.0) / (frame_h - 1);
    for (const Query& q : src.queries)
      if (q.signalled ? q.frame == t : t == 0)
        tracker.add_point_with_id(q.id, q.frame, q.x * sx, q.y * sy, rgb.size(1), rgb.size(0));
    collect(tracker.push(rgb, t, detail));
  }
  collect(tracker.finish());
  return out;
}

struct Difference {
  double median = 0, p90 = 0, p99 = 0, max = 0, visibility = 0;
  size_t entries = 0;
  double pixel_error = 0;  // the converted frames against the clip's, mean absolute levels of 255
};

// Position differences on entries the library calls visible; the largest
// visibility difference on all.
Difference compare(const Tracks& element, const Tracks& library) {
  fail_unless_equals_int(static_cast<int>(element.size()), static_cast<int>(library.size()));
  std::vector<double> d;
  Difference r;
  for (const auto& [key, l] : library) {
    auto e = element.find(key);
    fail_unless(e != element.end(), "frame %d point %u: not in the element's output", static_cast<int>(key.first),
                key.second);
    r.visibility = std::max(r.visibility, static_cast<double>(std::fabs(e->second[2] - l[2])));
    if (l[2] > 0.5f) d.push_back(std::hypot(e->second[0] - l[0], e->second[1] - l[1]));
  }
  std::sort(d.begin(), d.end());
  r.entries = d.size();
  fail_unless(r.entries > static_cast<size_t>(kFrames * 10), "too few visible entries to compare");
  r.median = d[d.size() / 2];
  r.p90 = d[static_cast<size_t>(0.90 * (d.size() - 1))];
  r.p99 = d[static_cast<size_t>(0.99 * (d.size() - 1))];
  r.max = d.back();
  return r;
}

void print(const char* what, const Difference& d) {
  std::printf("%s: %zu visible entries, position difference median %.4f p90 %.4f p99 %.4f max %.4f px, "
              "visibility %.4f\n", what, d.entries, d.median, d.p90, d.p99, d.max, d.visibility);
  std::fflush(stdout);
}

// The element on the clip in `format`, against the library on the frames
// as the element's FrameConverter makes them (the same numbers: <= 0.01 px),
// and against the library on the clip's own RGB frames (the conversion's
// difference, returned).
Difference check_format(const char* format, int width, int height) {
  const torch::Tensor video = clip(width, height);
  const PointSources src = sources(width, height);
  const std::vector<GstBuffer*> frames = buffers(video, format);
  const GstVideoInfo info = info_of(format, width, height);
  const Tracks element = run_element(frames, info, src);

  gsttaptr::FrameConverter converter(kModel, kModel);
  converter.configure(info, true);
  double pixel_error = 0;
  const Tracks converted = run_library(video.size(0), width, height, src, [&](int64_t t) {
    torch::Tensor rgb = converter.rgb(frames[t]);
    const torch::Tensor own = taptr::prepare_frames(video[t].unsqueeze(0), kModel, kModel);  // normalised
    const torch::Tensor mean = torch::tensor({0.485f, 0.456f, 0.406f}).view({1, 3, 1, 1});
    const torch::Tensor std = torch::tensor({0.229f, 0.224f, 0.225f}).view({1, 3, 1, 1});
    const torch::Tensor levels = ((own * std + mean) * 255)[0].permute({1, 2, 0});
    pixel_error += (levels - rgb.to(torch::kFloat32)).abs().mean().item<double>() / static_cast<double>(video.size(0));
    return std::make_pair(rgb, converter.gray(frames[t]));
  });
  // Against the clip's own frames, without re-acquisition: its choices are
  // all or nothing (4 px or more), and would turn a level's difference of the
  // frames into jumps that the resampler's bound is not about.
  const Refinements continuous{true, true, false};
  const Tracks element_continuous = run_element(frames, info, src, continuous);
  const Tracks own = run_library(video.size(0), width, height, src, [&](int64_t t) {
    return std::make_pair(video[t].contiguous(), torch::Tensor());
  }, continuous);
  for (GstBuffer* b : frames) gst_buffer_unref(b);

  const std::string name = std::string(format) + " " + std::to_string(width) + "x" + std::to_string(height);
  const Difference same = compare(element, converted);
  print((name + ", library on the element's conversion").c_str(), same);
  fail_unless(same.max <= 0.01 && same.visibility <= 1e-4, "%s: the element differs from the library", name.c_str());
  const Difference d = compare(element_continuous, own);
  std::printf("%s: the conversion differs from the library's input by %.3f levels (mean absolute, 0..255)\n",
              name.c_str(), pixel_error);
  print((name + ", library on the RGB frames (both without re-acquisition)").c_str(), d);
  Difference out = d;
  out.pixel_error = pixel_error;
  return out;
}

// `frame` (in `in`) through videoconvert ! videoscale (bilinear) to RGB at
// the model size: GStreamer's own elements, converting then scaling.
torch::Tensor videoconvert_videoscale(GstBuffer* frame, const GstVideoInfo& in) {
  GstElement* pipeline = gst_parse_launch(
      "appsrc name=src format=time ! videoconvert dither=none ! videoscale method=bilinear ! "
      "video/x-raw,format=RGB,width=256,height=256 ! appsink name=sink sync=false",
      nullptr);
  fail_unless(pipeline != nullptr);
  GstElement* src = gst_bin_get_by_name(GST_BIN(pipeline), "src");
  GstElement* sink = gst_bin_get_by_name(GST_BIN(pipeline), "sink");
  GstCaps* caps = gst_video_info_to_caps(&in);
  g_object_set(src, "caps", caps, nullptr);
  gst_caps_unref(caps);
  gst_element_set_state(pipeline, GST_STATE_PLAYING);
  GstFlowReturn ret = GST_FLOW_ERROR;
  g_signal_emit_by_name(src, "push-buffer", frame, &ret);
  fail_unless_equals_int(ret, GST_FLOW_OK);
  g_signal_emit_by_name(src, "end-of-stream", &ret);
  GstSample* sample = nullptr;
  g_signal_emit_by_name(sink, "pull-sample", &sample);
  fail_unless(sample != nullptr, "videoconvert ! videoscale gave no frame");
  GstVideoInfo out;
  fail_unless(gst_video_info_from_caps(&out, gst_sample_get_caps(sample)));
  GstVideoFrame vf;
  fail_unless(gst_video_frame_map(&vf, &out, gst_sample_get_buffer(sample), GST_MAP_READ));
  torch::Tensor t = torch::from_blob(GST_VIDEO_FRAME_PLANE_DATA(&vf, 0), {kModel, kModel, 3},
                                     {GST_VIDEO_FRAME_PLANE_STRIDE(&vf, 0), 3, 1}, torch::kUInt8)
                        .clone();
  gst_video_frame_unmap(&vf);
  gst_sample_unref(sample);
  gst_element_set_state(pipeline, GST_STATE_NULL);
  gst_object_unref(src);
  gst_object_unref(sink);
  gst_object_unref(pipeline);
  return t;
}

struct LevelError {
  double mean = 0, p99 = 0;
};

LevelError level_error(const torch::Tensor& a, const torch::Tensor& b) {
  const torch::Tensor d = (a.to(torch::kFloat32) - b.to(torch::kFloat32)).abs().flatten();
  const torch::Tensor sorted = std::get<0>(d.sort());
  return {d.mean().item<double>(), sorted[static_cast<int64_t>(0.99 * (sorted.size(0) - 1))].item<double>()};
}

// FrameConverter's RGB at the model size against videoconvert ! videoscale
// on frames of the clip in `format`. `as`: FrameConverter reads the bytes as
// another format (swapped chroma planes, a converter with that bug), to show
// that the bound sees it.
LevelError converter_against_gstreamer(const char* format, int width, int height, const char* as = nullptr) {
  const torch::Tensor video = clip(width, height).narrow(0, 0, 3);
  const std::vector<GstBuffer*> frames = buffers(video, format);
  const GstVideoInfo info = info_of(format, width, height);
  gsttaptr::FrameConverter converter(kModel, kModel);
  converter.configure(info_of(as ? as : format, width, height), false);
  LevelError worst;
  for (GstBuffer* b : frames) {
    const LevelError e = level_error(converter.rgb(b), videoconvert_videoscale(b, info));
    worst.mean = std::max(worst.mean, e.mean);
    worst.p99 = std::max(worst.p99, e.p99);
    gst_buffer_unref(b);
  }
  std::printf("FrameConverter against videoconvert ! videoscale, %s %dx%d%s%s: mean %.3f, p99 %.1f levels of 255\n",
              format, width, height, as ? " read as " : "", as ? as : "", worst.mean, worst.p99);
  std::fflush(stdout);
  return worst;
}

}  // namespace

// The element's conversion (one GstVideoConverter pass: colour and bilinear
// scale together) against GStreamer's elements (videoconvert, then
// videoscale), so that a wrong colour matrix, swapped chroma planes or a bad
// resize in FrameConverter shows. At the model size (no scaling) they are
// the same arithmetic: measured 0 levels of 255 (bound: mean 0.5, p99 2).
// At other sizes the one pass scales the planes before it converts, the
// elements after: measured means 1.1 (NV12 320x240), 1.5 (RGB 199x301), 1.6
// (BGRx 321x241), 4.5 (I420 321x241, whose 4:2:0 chroma of an odd size
// and sharp coloured textures differ most), p99 7 to 28 (bound: mean 6, p99
// 40). FrameConverter reading the I420 or NV12 bytes as YV12 or NV21 (its
// chroma swapped) is far beyond the bound.
#define SAME_SIZE_MEAN_LEVELS 0.5
#define SAME_SIZE_P99_LEVELS 2.0
#define SCALED_MEAN_LEVELS 6.0
#define SCALED_P99_LEVELS 40.0
GST_START_TEST(test_converter_equals_videoconvert_videoscale) {
  const struct {
    const char* format;
    int width, height;
  } cases[] = {{"I420", 256, 256}, {"NV12", 256, 256}, {"BGRx", 256, 256}, {"RGB", 256, 256},
               {"I420", 321, 241}, {"NV12", 320, 240}, {"BGRx", 321, 241}, {"RGB", 199, 301}};
  for (const auto& c : cases) {
    const LevelError e = converter_against_gstreamer(c.format, c.width, c.height);
    const bool scaled = c.width != kModel || c.height != kModel;
    fail_unless(e.mean <= (scaled ? SCALED_MEAN_LEVELS : SAME_SIZE_MEAN_LEVELS) &&
                    e.p99 <= (scaled ? SCALED_P99_LEVELS : SAME_SIZE_P99_LEVELS),
                "%s %dx%d: FrameConverter differs from videoconvert ! videoscale by %.3f levels (p99 %.1f)", c.format,
                c.width, c.height, e.mean, e.p99);
  }
  const LevelError swapped = converter_against_gstreamer("I420", 256, 256, "YV12");
  fail_unless(swapped.mean > 2 * SCALED_MEAN_LEVELS, "swapped chroma planes within the bound (%.3f)", swapped.mean);
  const LevelError nv21 = converter_against_gstreamer("NV12", 256, 256, "NV21");
  fail_unless(nv21.mean > 2 * SCALED_MEAN_LEVELS, "swapped chroma within the bound (%.3f)", nv21.mean);
  const LevelError odd = converter_against_gstreamer("I420", 321, 241, "YV12");
  fail_unless(odd.mean > SCALED_MEAN_LEVELS, "swapped chroma planes within the bound (%.3f)", odd.mean);
}
GST_END_TEST;

namespace {

// A refinement part turned off on the element (`without`): the element must
// equal the library with the same part off. Returns the element's difference
// from `reference` (the default, unless given), for the caller to check what
// the part changes on this clip.
Difference check_without(const char* part, const Refinements& without, const Refinements& reference = {}) {
  const torch::Tensor video = clip(kModel, kModel);
  const PointSources src = sources(kModel, kModel);
  const std::vector<GstBuffer*> frames = buffers(video, "RGB");
  const GstVideoInfo info = info_of("RGB", kModel, kModel);
  const Tracks element = run_element(frames, info, src, without);
  const Tracks by_reference = run_element(frames, info, src, reference);
  for (GstBuffer* b : frames) gst_buffer_unref(b);
  auto own = [&](int64_t t) { return std::make_pair(video[t].contiguous(), torch::Tensor()); };
  const Tracks library = run_library(video.size(0), kModel, kModel, src, own, without);
  const Difference same = compare(element, library);
  print((std::string("RGB without ") + part + ", library without it").c_str(), same);
  fail_unless(same.max <= 0.01 && same.visibility <= 1e-4, "without %s: the element differs from the library without it",
              part);
  const Difference d = compare(element, by_reference);
  print((std::string("RGB without ") + part + ", the element with it").c_str(), d);
  return d;
}

// late-query-motion=false differs from the default on this clip (its late
// queries, from add-point and the query file, are moved by the default) in
// positions only. Both without the visibility check, which judges the moved
// positions, and without the correction feedback, through which the model's
// own visibilities change with them.
void check_without_late_query_motion() {
  const Difference d = check_without("late-query motion", {false, false, true, false}, {true, false, true, false});
  fail_unless(d.max > 0.1, "late-query-motion=false changes nothing on this clip's late queries");
  fail_unless(d.visibility == 0, "the late-query motion changed a visibility");
}

// visibility-check=false: the same positions as the default, other
// visibilities on this clip.
void check_without_visibility_check() {
  const Difference d = check_without("the visibility check", {true, false});
  fail_unless(d.max == 0, "the visibility check moved a point");
  fail_unless(d.visibility > 0.01, "visibility-check=false changes no visibility on this clip");
}

// reacquisition=false: some positions of this clip differ from the default.
void check_without_reacquisition() {
  const Difference d = check_without("re-acquisition", {true, true, false});
  fail_unless(d.max > 0.1, "reacquisition=false changes nothing on this clip");
}

// correction-feedback=false: the model tracks some points on from elsewhere.
void check_without_correction_feedback() {
  const Difference d = check_without("correction feedback", {true, true, true, false});
  fail_unless(d.max > 0.1, "correction-feedback=false changes nothing on this clip");
}

}  // namespace

// The frames the model sees against the clip's (pixel_error): the same at
// the model size in RGB and BGRx (up to the normalisation's rounding),
// within the 4:2:0 chroma loss of this clip through I420 and NV12 (measured
// 7.4 levels), within the resamplers' difference at another size (1.1).
#define SAME_FRAMES_LEVELS 0.01
#define CHROMA_420_LEVELS 9.0
#define RESIZE_LEVELS 1.5
GST_START_TEST(test_rgb_at_the_model_size) {
  const Difference d = check_format("RGB", kModel, kModel);
  fail_unless(d.max <= 0.01 && d.visibility <= 1e-4, "RGB: the element differs from the library");
  fail_unless(d.pixel_error <= SAME_FRAMES_LEVELS, "RGB: the frames differ by %.3f levels", d.pixel_error);
}
GST_END_TEST;

GST_START_TEST(test_bgrx_at_the_model_size) {
  const Difference d = check_format("BGRx", kModel, kModel);
  fail_unless(d.max <= 0.01 && d.visibility <= 1e-4, "BGRx: the element differs from the library");
  fail_unless(d.pixel_error <= SAME_FRAMES_LEVELS, "BGRx: the frames differ by %.3f levels", d.pixel_error);
}
GST_END_TEST;

// Converted frames: the library on the element's own conversion is checked
// to 0.01 px in check_format(). Against the clip's RGB frames the frames
// differ (measured here: 7.4 levels of 255 on average through 4:2:0 chroma
// on this clip of sharp coloured textures, 1.1 through the other resampler),
// which moves most points by a fraction of a pixel and makes a few follow
// another surface for some frames; so the bound is on the median and the
// 90th percentile (measured, both sides without re-acquisition: I420 0.16 /
// 0.99 px, NV12 0.11 / 0.47 px, 320x240 0.11 / 1.27 px; docs/taptr-element.md,
// "The element and the library").
GST_START_TEST(test_i420_at_the_model_size) {
  const Difference d = check_format("I420", kModel, kModel);
  fail_unless(d.median <= 0.5 && d.p90 <= 5.0, "I420: beyond the conversion's bound");
  fail_unless(d.pixel_error <= CHROMA_420_LEVELS, "I420: the frames differ by %.3f levels", d.pixel_error);
}
GST_END_TEST;

GST_START_TEST(test_nv12_at_the_model_size) {
  const Difference d = check_format("NV12", kModel, kModel);
  fail_unless(d.median <= 0.5 && d.p90 <= 5.0, "NV12: beyond the conversion's bound");
  fail_unless(d.pixel_error <= CHROMA_420_LEVELS, "NV12: the frames differ by %.3f levels", d.pixel_error);
}
GST_END_TEST;

GST_START_TEST(test_rgb_at_another_size) {
  const Difference d = check_format("RGB", 320, 240);
  fail_unless(d.median <= 0.5 && d.p90 <= 2.5, "320x240: beyond the resize's bound");
  fail_unless(d.pixel_error <= RESIZE_LEVELS, "320x240: the frames differ by %.3f levels", d.pixel_error);
}
GST_END_TEST;


GST_START_TEST(test_without_late_query_motion) { check_without_late_query_motion(); }
GST_END_TEST;

GST_START_TEST(test_without_visibility_check) { check_without_visibility_check(); }
GST_END_TEST;

GST_START_TEST(test_without_reacquisition) { check_without_reacquisition(); }
GST_END_TEST;

GST_START_TEST(test_without_correction_feedback) { check_without_correction_feedback(); }
GST_END_TEST;

static Suite* element_equals_library_suite(void) {
  Suite* s = suite_create("element-equals-library");
  TCase* tc = tcase_create("tracks");
  tcase_set_timeout(tc, 600);
  suite_add_tcase(s, tc);
  tcase_add_test(tc, test_rgb_at_the_model_size);
  tcase_add_test(tc, test_bgrx_at_the_model_size);
  tcase_add_test(tc, test_i420_at_the_model_size);
  tcase_add_test(tc, test_nv12_at_the_model_size);
  tcase_add_test(tc, test_rgb_at_another_size);
  tcase_add_test(tc, test_without_late_query_motion);
  tcase_add_test(tc, test_without_visibility_check);
  tcase_add_test(tc, test_without_reacquisition);
  tcase_add_test(tc, test_without_correction_feedback);
  // A case of its own: it needs no model (CK_RUN_CASE=converter).
  TCase* conv = tcase_create("converter");
  tcase_set_timeout(conv, 300);
  suite_add_tcase(s, conv);
  tcase_add_test(conv, test_converter_equals_videoconvert_videoscale);
  return s;
}

GST_CHECK_MAIN(element_equals_library);
