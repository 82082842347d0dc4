#include "taptr/training/cost_volume_check.h"

#include "taptr/runtime/error.h"
#include "taptr/tracking/frame_preprocessing.h"
#include "taptr/training/tracking_loss.h"
#include "taptr/training/unrolled_tracker.h"

namespace taptr {

CostVolumeCheck check_cost_volume(TaptrModel& model, const std::vector<SyntheticVideo>& clips) {
  torch::NoGradGuard no_grad;
  const bool was_training = model->is_training();
  model->eval();
  const ModelConfig& cfg = model->config();
  const int64_t H = cfg.input_height, W = cfg.input_width;
  CostVolumeCheck result;
  std::vector<double> hits;
  for (const auto& clip : clips) {
    const int64_t T = clip.video.size(0), h_in = clip.video.size(1), w_in = clip.video.size(2);
    if (T < cfg.sliding_window_size) throw Error("cost-volume check: clips need at least one window of frames");
    const auto device = model->parameters().front().device();
    auto frames = prepare_frames(clip.video.to(device), H, W);
    // Model-input coordinates, normalised as the tracker normalises them.
    auto scale = torch::tensor({static_cast<float>(W) / w_in, static_cast<float>(H) / h_in});
    auto to_norm = [&](const torch::Tensor& xy) {
      auto m = (xy + 0.5) * scale - 0.5;
      return m / torch::tensor({static_cast<float>(W - 1), static_cast<float>(H - 1)});
    };
    auto queries = torch::cat({clip.queries.narrow(1, 0, 1), to_norm(clip.queries.narrow(1, 1, 2))}, 1).to(device);
    auto gt = to_norm(clip.tracks).transpose(0, 1);  // [T, N, 2]
    auto out = run_unrolled_windows(model, frames, queries, false, true);
    auto qframe = clip.queries.select(1, 0).round().to(torch::kLong);
    auto t_idx = torch::arange(T, torch::kLong).unsqueeze(1);
    auto inside = (gt >= 0).all(-1) & (gt <= 1).all(-1);
    auto mask = (t_idx > qframe.unsqueeze(0)) & ~clip.occluded.transpose(0, 1).to(torch::kBool) & inside;
    result.entries += mask.sum().item<int64_t>();
    if (hits.empty()) hits.assign(out.query_correlation.size(), 0.0);
    const int64_t h0 = out.query_correlation.front().size(2), w0 = out.query_correlation.front().size(3);
    for (size_t l = 0; l < out.query_correlation.size(); ++l) {
      auto corr = out.query_correlation[l].cpu();  // [T, N, h, w]
      const int64_t h = corr.size(2), w = corr.size(3);
      if (result.levels.size() <= l) result.levels.push_back({h, w, 0});
      auto am = corr.flatten(2).argmax(-1);
      auto cx = (am % w).to(torch::kFloat), cy = (am / w).to(torch::kFloat);
      auto cells = cost_volume_cells(gt, static_cast<int64_t>(l), h0, w0);
      auto within = ((cx - cells.select(-1, 0)).abs() <= 1) & ((cy - cells.select(-1, 1)).abs() <= 1);
      hits[l] += (within & mask).sum().item<double>();
    }
  }
  for (size_t l = 0; l < result.levels.size(); ++l)
    result.levels[l].peak_within_cell = result.entries > 0 ? hits[l] / static_cast<double>(result.entries) : 0;
  if (was_training) model->train();
  return result;
}

}  // namespace taptr
