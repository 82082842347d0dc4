#include "taptr/training/tracking_loss.h"

#include <cmath>

#include "taptr/runtime/error.h"
#include "taptr/runtime/training_kernels.h"
#include "taptr/training/matching_cross_entropy.h"

namespace taptr {

torch::Tensor sigmoid_focal_loss(const torch::Tensor& logits, const torch::Tensor& targets, double alpha, double gamma) {
  auto p = torch::sigmoid(logits);
  auto ce = torch::binary_cross_entropy_with_logits(logits, targets, {}, {}, at::Reduction::None);
  auto p_t = p * targets + (1 - p) * (1 - targets);
  auto loss = ce * torch::pow(1 - p_t, gamma);
  if (alpha >= 0) loss = loss * (alpha * targets + (1 - alpha) * (1 - targets));
  return loss;
}

torch::Tensor cost_volume_cells(const torch::Tensor& xy, int64_t level, int64_t h0, int64_t w0) {
  const double div = std::pow(2.0, static_cast<double>(level));
  return torch::stack({xy.select(-1, 0) * ((static_cast<double>(w0) - 1) / div),
                       xy.select(-1, 1) * ((static_cast<double>(h0) - 1) / div)},
                      -1);
}

torch::Tensor matching_loss(const std::vector<torch::Tensor>& correlation, const torch::Tensor& gt_tracks,
                            const torch::Tensor& gt_occluded, const torch::Tensor& query_frames) {
  if (correlation.empty()) throw Error("the matching loss needs the query correlation (run_unrolled_windows)");
  const int64_t T = correlation.front().size(0), N = correlation.front().size(1);
  auto gt = gt_tracks.transpose(0, 1).to(correlation.front().dtype());  // [T, N, 2]
  auto t_idx = torch::arange(T, query_frames.options()).unsqueeze(1);
  auto inside = (gt >= 0).all(-1) & (gt <= 1).all(-1);
  auto mask = ((t_idx > query_frames.unsqueeze(0)) & ~gt_occluded.transpose(0, 1) & inside).to(gt.dtype());  // [T, N]
  auto count = torch::clamp_min(mask.sum(), 1.0);
  auto total = torch::zeros({}, gt.options());
  const int64_t h0 = correlation.front().size(2), w0 = correlation.front().size(3);
  const bool fused = training_kernels() && correlation.front().device().is_cpu() &&
                     correlation.front().scalar_type() == torch::kFloat32;
  for (size_t l = 0; l < correlation.size(); ++l) {
    const auto& corr = correlation[l];
    const int64_t h = corr.size(2), w = corr.size(3);
    auto cells = cost_volume_cells(gt, static_cast<int64_t>(l), h0, w0);
    auto u = cells.select(-1, 0), v = cells.select(-1, 1);
    auto u0 = u.floor(), v0 = v.floor();
    auto fu = u - u0, fv = v - v0;
    // The bilinear corners of the true position, weight zero off the map.
    std::vector<torch::Tensor> indices, weights;
    for (int dy = 0; dy < 2; ++dy)
      for (int dx = 0; dx < 2; ++dx) {
        auto cu = u0 + dx, cv = v0 + dy;
        auto weight = (dx ? fu : 1 - fu) * (dy ? fv : 1 - fv);
        auto valid = (cu >= 0) & (cu <= w - 1) & (cv >= 0) & (cv <= h - 1);
        indices.push_back((cv.clamp(0, h - 1) * w + cu.clamp(0, w - 1)).to(torch::kLong));
        weights.push_back(weight * valid.to(gt.dtype()));
      }
    auto index = torch::stack(indices, -1), corner = torch::stack(weights, -1);  // [T, N, 4]
    corner = corner / torch::clamp_min(corner.sum(-1, true), 1e-6);
    if (fused) {
      total = total + matching_cross_entropy(corr.reshape({T * N, h * w}), index.view({T * N, 4}),
                                             corner.view({T * N, 4}), (mask / count).view({T * N}));
      continue;
    }
    auto target = torch::zeros({T, N, h * w}, gt.options());
    target.scatter_add_(2, index, corner);
    auto log_p = torch::log_softmax(corr.reshape({T, N, h * w}), -1);
    total = total + (-(target * log_p).sum(-1) * mask).sum() / count;
  }
  return total / static_cast<double>(correlation.size());
}

TrackingLoss tracking_loss(const UnrolledOutput& out, const torch::Tensor& gt_tracks, const torch::Tensor& gt_occluded,
                           const torch::Tensor& query_frames, const TrackingLossWeights& w) {
  const int64_t T = out.loc_logits.front().size(0);
  auto gt = gt_tracks.transpose(0, 1).to(out.loc_logits.front().dtype());  // [T, N, 2]
  auto occluded = gt_occluded.transpose(0, 1);                              // [T, N]
  auto t_idx = torch::arange(T, query_frames.options()).unsqueeze(1);
  auto update = t_idx > query_frames.unsqueeze(0);  // [T, N]
  // ignore_outsight: locations count only where the truth is inside the image.
  auto inside = (gt >= 0).all(-1) & (gt <= 1).all(-1);
  auto loc_mask = (update & inside).to(gt.dtype()).unsqueeze(-1);
  auto loc_count = torch::clamp_min(loc_mask.sum(), 1.0);

  TrackingLoss res;
  auto location = torch::zeros({}, gt.options());
  for (const auto& logits : out.loc_logits) {
    auto xy = torch::sigmoid(logits.narrow(-1, 0, 2));
    location = location + w.location * ((xy - gt).abs() * loc_mask).sum() / loc_count;
  }
  // One-hot targets: label 1 = visible, 2 = occluded.
  auto vis_mask = update.to(gt.dtype()).unsqueeze(-1);
  auto targets = torch::zeros_like(out.vis_logits.back());
  targets.select(-1, 1).copy_((~occluded).to(gt.dtype()));
  targets.select(-1, 2).copy_(occluded.to(gt.dtype()));
  auto focal = sigmoid_focal_loss(out.vis_logits.back(), targets, w.focal_alpha, w.focal_gamma);
  // Mean over entries and classes, times the number of classes.
  auto visibility = w.visibility * (focal * vis_mask).sum() / torch::clamp_min(vis_mask.sum(), 1.0);

  res.total = location + visibility;
  res.matching = torch::zeros({}, gt.options());
  if (w.matching > 0) {
    auto matching = w.matching * matching_loss(out.query_correlation, gt_tracks, gt_occluded, query_frames);
    res.total = res.total + matching;
    res.matching = matching.detach();
  }
  res.location = location.detach();
  res.visibility = visibility.detach();
  return res;
}

}  // namespace taptr
