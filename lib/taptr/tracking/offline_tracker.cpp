#include "taptr/tracking/offline_tracker.h"

#include <chrono>
#include <set>

#include <torch/cuda.h>

#include "taptr/io/tap_clip.h"
#include "taptr/model/logit.h"
#include "taptr/model/window_schedule.h"
#include "taptr/model/window_update.h"
#include "taptr/runtime/error.h"
#include "taptr/tracking/frame_preprocessing.h"

namespace taptr {

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0, const torch::Tensor& any) {
  if (any.is_cuda()) torch::cuda::synchronize();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

OfflineResult track_offline(TaptrModel& model, const torch::Tensor& frames_in, const torch::Tensor& queries,
                            const OfflineOptions& options) {
  torch::InferenceMode inference;
  const ModelConfig& cfg = model->config();
  const int64_t S = cfg.sliding_window_size, stride = cfg.sliding_window_stride;
  const int64_t T = frames_in.size(0), N = queries.size(0), C = cfg.hidden_dim, D = cfg.dec_layers;
  if (N == 0) throw Error("no query points");

  // Short clips: repeat the last frame up to one window.
  torch::Tensor frames = frames_in;
  if (T < S) frames = torch::cat({frames_in, frames_in.narrow(0, T - 1, 1).expand({S - T, -1, -1, -1})}, 0);
  const int64_t Tp = frames.size(0);
  const auto device = frames.device();
  auto fopts = frames.options();

  OfflineResult result;

  // Video preparation: every frame once.
  std::vector<torch::Tensor> memory_chunks;
  const int64_t batch = std::max<int64_t>(1, options.encode_batch);
  for (int64_t t0 = 0; t0 < Tp; t0 += batch) {
    const int64_t n = std::min(batch, Tp - t0);
    const int64_t dbg = (options.debug_frame >= t0 && options.debug_frame < t0 + n) ? options.debug_frame - t0 : -1;
    memory_chunks.push_back(model->encode_frames(frames.narrow(0, t0, n), options.sink, dbg, &result.encode_timing));
  }
  auto memory = torch::cat(memory_chunks, 0);  // [Tp, Len, C]
  memory_chunks.clear();
  const FeatureLevels levels = model->feature_levels(frames.size(2), frames.size(3));

  // Query preparation: content from each point's query frame.
  auto t_query = std::chrono::steady_clock::now();
  auto q = queries.to(device, torch::kFloat32);
  auto qframe = q.select(1, 0).round().to(torch::kLong);
  auto xy = q.narrow(1, 1, 2).contiguous();
  auto samples = torch::zeros({N, levels.count() * C}, fopts);
  auto qframe_cpu = qframe.cpu();
  std::set<int64_t> frames_with_queries(qframe_cpu.data_ptr<int64_t>(), qframe_cpu.data_ptr<int64_t>() + N);
  for (int64_t f : frames_with_queries) {
    auto idx = (qframe == f).nonzero().squeeze(1);
    samples.index_copy_(0, idx, model->sample_query_features(memory[f], xy.index_select(0, idx), levels, options.official_hw_swap));
  }
  if (options.sink) options.sink("debug.query_sampled", samples);
  auto f0 = model->initial_content(samples);  // [N, C]
  if (options.sink) options.sink("debug.query_content", f0);
  result.query_init_s = seconds_since(t_query, f0);

  auto t_idx = torch::arange(Tp, torch::TensorOptions().dtype(torch::kLong).device(device)).unsqueeze(1);
  auto tracking = t_idx >= qframe.unsqueeze(0);  // [Tp, N]
  auto update = t_idx > qframe.unsqueeze(0);     // [Tp, N]

  auto init_logit = torch::cat({inverse_sigmoid(xy), torch::zeros({N, 2}, fopts)}, 1);  // (x, y, w=h=logit(0.5)=0)
  auto init_vis = torch::zeros({N, 3}, fopts);
  init_vis.select(1, 1).fill_(1);  // one-hot of label 1 (visible)
  std::vector<torch::Tensor> E, V;
  for (int64_t l = 0; l < D; ++l) {
    E.push_back(init_logit.unsqueeze(0).expand({Tp, N, 4}).clone());
    V.push_back(init_vis.unsqueeze(0).expand({Tp, N, 3}).clone());
  }
  auto content = f0.unsqueeze(0).expand({Tp, N, C}).clone();
  const auto initial_content = content.clone();

  const auto windows = window_schedule(Tp, S, stride);
  // Official long-video rule: content is copied forward only every `gap` windows.
  const int64_t gap = cfg.dropout_update_query_between_window > 0 ? content_padding_gap(Tp) : 1;
  for (size_t wi = 0; wi < windows.size(); ++wi) {
    const Window& w = windows[wi];
    auto t_win = std::chrono::steady_clock::now();
    auto u = update.narrow(0, w.head, S);
    if (!u.any().item<bool>()) {
      result.windows.push_back({w.id, w.head, w.tail, false, 0.0});
      continue;
    }
    DebugSink window_sink = nullptr;
    if (options.sink) {
      const std::string prefix = "debug.window" + std::to_string(w.id) + ".";
      window_sink = [&, prefix](const std::string& name, const torch::Tensor& t) { options.sink(prefix + name, t); };
    }
    // Per-window features, as the official code computes them (the online
    // tracker caches them per frame instead).
    std::vector<FrameFeatures> frame_features;
    for (int64_t s = 0; s < S; ++s)
      frame_features.push_back(model->transformer->decoder->frame_features(memory[w.head + s], levels));
    WindowFeatures features;
    for (const auto& f : frame_features) features.push_back(&f);
    auto out = model->transformer->decoder->forward(content.narrow(0, w.head, S), E[D - 1].narrow(0, w.head, S), u,
                                                    tracking.narrow(0, w.head, S), features, levels,
                                                    options.official_hw_swap, window_sink);
    WindowBuffers buffers;
    for (int64_t l = 0; l < D; ++l) {
      buffers.loc_logits.push_back(E[l].narrow(0, w.head, S));
      buffers.vis_logits.push_back(V[l].narrow(0, w.head, S));
    }
    buffers.content = content.narrow(0, w.head, S);
    buffers.initial_content = initial_content.narrow(0, w.head, S);
    WindowBuffers updated = updated_window_buffers(model, buffers, out, u, false);
    for (int64_t l = 0; l < D; ++l) {
      buffers.loc_logits[l].copy_(updated.loc_logits[l]);
      buffers.vis_logits[l].copy_(updated.vis_logits[l]);
    }
    buffers.content.copy_(updated.content);
    const bool last = wi + 1 == windows.size();
    if (!last && w.tail + 1 < Tp) {
      const int64_t rest = Tp - w.tail - 1;
      for (int64_t l = 0; l < D; ++l) {
        E[l].narrow(0, w.tail + 1, rest).copy_(E[l][w.tail].unsqueeze(0).expand({rest, N, 4}));
        V[l].narrow(0, w.tail + 1, rest).copy_(V[l][w.tail].unsqueeze(0).expand({rest, N, 3}));
      }
      if (w.id % gap == 0) content.narrow(0, w.tail + 1, rest).copy_(content[w.tail].unsqueeze(0).expand({rest, N, C}));
    }
    result.windows.push_back({w.id, w.head, w.tail, true, seconds_since(t_win, content)});
  }

  for (int64_t l = 0; l < D; ++l) {
    result.loc_logits.push_back(E[l].narrow(0, 0, T).transpose(0, 1).contiguous());
    result.vis_logits.push_back(V[l].narrow(0, 0, T).transpose(0, 1).contiguous());
  }
  result.xy = torch::sigmoid(result.loc_logits.back().narrow(-1, 0, 2));
  result.visibility = torch::sigmoid(result.vis_logits.back().select(-1, 1));
  return result;
}

ClipTracks track_clip(TaptrModel& model, const torch::Tensor& video, const torch::Tensor& queries, const ClipOptions& options) {
  torch::InferenceMode inference;
  if (video.dim() != 4 || video.size(3) != 3 || video.scalar_type() != torch::kUInt8)
    throw Error("video must be uint8 [T, H, W, 3] RGB");
  const int64_t T = video.size(0), H = video.size(1), W = video.size(2);
  validate_queries(queries, T, H, W, "queries");
  const ModelConfig& cfg = model->config();
  int64_t mh = options.input_height, mw = options.input_width;
  if (mh == 0 || mw == 0) {
    mh = cfg.input_height;
    mw = cfg.input_width;
  } else if (mh < 0 || mw < 0) {
    mh = H;
    mw = W;
  }
  auto frames = prepare_frames(video.to(options.device), mh, mw);
  // Normalised coordinates are the same in the video and in the model input
  // (pixel/(size-1) on both sides), so mapping both ways is exact.
  auto q = queries.to(torch::kFloat32).clone();
  q.select(1, 1).div_(static_cast<float>(W - 1));
  q.select(1, 2).div_(static_cast<float>(H - 1));
  ClipTracks out;
  out.raw = track_offline(model, frames, q.to(options.device), options.offline);
  auto scale = torch::tensor({static_cast<float>(W - 1), static_cast<float>(H - 1)});
  out.tracks = (out.raw.xy.cpu() * scale).contiguous();
  out.visibility = out.raw.visibility.cpu().contiguous();
  auto before_query = torch::arange(T).unsqueeze(0) < queries.select(1, 0).round().to(torch::kLong).unsqueeze(1);
  out.occluded = ((out.visibility <= 0.5) | before_query).to(torch::kUInt8);
  return out;
}

bool is_device_name(const std::string& name) {
  if (name == "cpu" || name == "cuda" || name == "auto") return true;
  return name.rfind("cuda:", 0) == 0 && name.size() > 5 && name.size() < 9 &&
         name.find_first_not_of("0123456789", 5) == std::string::npos;
}

torch::Device parse_device(const std::string& name) {
  if (!is_device_name(name)) throw Error("device \"" + name + "\": expected cpu, cuda, cuda:N or auto");
  if (name == "cpu") return torch::kCPU;
  if (name == "auto") return torch::cuda::is_available() ? torch::Device(torch::kCUDA, 0) : torch::Device(torch::kCPU);
  {
    if (!torch::cuda::is_available())
      throw Error("device \"" + name + "\": this LibTorch has no CUDA or no CUDA device is present");
    int64_t index = 0;
    if (name.size() > 5) {
      index = std::stoll(name.substr(5));
      if (index >= static_cast<int64_t>(torch::cuda::device_count()))
        throw Error("device \"" + name + "\": only " + std::to_string(torch::cuda::device_count()) + " CUDA devices");
    }
    return torch::Device(torch::kCUDA, static_cast<c10::DeviceIndex>(index));
  }
}

}  // namespace taptr
