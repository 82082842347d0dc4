#include "taptr/training/tracking_loss.h"

namespace taptr {

torch::Tensor sigmoid_focal_loss(const torch::Tensor& logits, const torch::Tensor& targets, double alpha, double gamma) {
  auto p = torch::sigmoid(logits);
  auto ce = torch::binary_cross_entropy_with_logits(logits, targets, {}, {}, at::Reduction::None);
  auto p_t = p * targets + (1 - p) * (1 - targets);
  auto loss = ce * torch::pow(1 - p_t, gamma);
  if (alpha >= 0) loss = loss * (alpha * targets + (1 - alpha) * (1 - targets));
  return loss;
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
  res.location = location.detach();
  res.visibility = visibility.detach();
  return res;
}

}  // namespace taptr
