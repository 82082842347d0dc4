#include "taptr/training/unrolled_tracker.h"

#include <cmath>
#include <set>

#include "taptr/model/kernels/fast_linear.h"
#include "taptr/model/logit.h"
#include "taptr/model/window_schedule.h"
#include "taptr/model/window_update.h"
#include "taptr/runtime/error.h"
#include "taptr/runtime/phase_clock.h"

namespace taptr {

namespace {

// Rows [head, head + n) of per-frame tensors, stacked to [n, ...].
torch::Tensor stack_rows(const std::vector<torch::Tensor>& rows, int64_t head, int64_t n) {
  return torch::stack(std::vector<torch::Tensor>(rows.begin() + head, rows.begin() + head + n), 0);
}

void put_rows(std::vector<torch::Tensor>& rows, int64_t head, const torch::Tensor& stacked) {
  auto parts = stacked.unbind(0);
  for (size_t s = 0; s < parts.size(); ++s) rows[head + s] = parts[s];
}

}  // namespace

UnrolledOutput run_unrolled_windows(TaptrModel& model, const torch::Tensor& frames, const torch::Tensor& queries,
                                    bool training, bool query_correlation, UnrolledTiming* timing) {
  PhaseClock lap(timing != nullptr, frames.is_cuda());
  const ModelConfig& cfg = model->config();
  const int64_t S = cfg.sliding_window_size, stride = cfg.sliding_window_stride, D = cfg.dec_layers;
  const int64_t T = frames.size(0), N = queries.size(0);
  if (T < S) throw Error("training clips need at least " + std::to_string(S) + " frames, got " + std::to_string(T));
  if (N == 0) throw Error("no query points");
  const auto fopts = frames.options();
  const FeatureLevels levels = model->feature_levels(frames.size(2), frames.size(3));

  // One view per frame, made once: indexing memory[t] per use would give each
  // use a backward that zero-fills and adds a gradient the size of the whole
  // clip's memory; unbind's backward stacks the per-frame gradients once.
  const auto memory =
      model->encode_frames(frames, nullptr, -1, timing ? &timing->encode : nullptr).unbind(0);  // T x [Len, C]
  lap(nullptr);

  // Query content from each point's query frame.
  auto qframe = queries.select(1, 0).round().to(torch::kLong);
  auto xy = queries.narrow(1, 1, 2).contiguous();
  auto qframe_cpu = qframe.cpu();
  std::set<int64_t> query_frames(qframe_cpu.data_ptr<int64_t>(), qframe_cpu.data_ptr<int64_t>() + N);
  std::vector<torch::Tensor> sample_parts, index_parts;
  for (int64_t f : query_frames) {
    auto idx = (qframe == f).nonzero().squeeze(1);
    sample_parts.push_back(model->sample_query_features(memory[f], xy.index_select(0, idx), levels, false));
    index_parts.push_back(idx);
  }
  auto order = torch::cat(index_parts);
  auto samples = torch::cat(sample_parts).index_select(0, torch::argsort(order));
  auto f0 = model->initial_content(samples);  // [N, C]

  auto t_idx = torch::arange(T, fopts.dtype(torch::kLong)).unsqueeze(1);
  auto tracking = t_idx >= qframe.unsqueeze(0);  // [T, N]
  auto update = t_idx > qframe.unsqueeze(0);     // [T, N]

  auto init_logit = torch::cat({inverse_sigmoid(xy), torch::zeros({N, 2}, fopts)}, 1);
  auto init_vis = torch::zeros({N, 3}, fopts);
  init_vis.select(1, 1).fill_(1);
  std::vector<std::vector<torch::Tensor>> E(D, std::vector<torch::Tensor>(T, init_logit)),
      V(D, std::vector<torch::Tensor>(T, init_vis));
  std::vector<torch::Tensor> content(T, f0);
  auto initial = f0.unsqueeze(0).expand({S, N, f0.size(1)});

  // Per-frame decoder features, once per frame (shared by the windows).
  std::vector<FrameFeatures> frame_features;
  frame_features.reserve(T);
  lap(timing ? &timing->query_s : nullptr);
  for (int64_t t = 0; t < T; ++t) frame_features.push_back(model->transformer->decoder->frame_features(memory[t], levels));
  lap(timing ? &timing->windows_s : nullptr);

  UnrolledOutput result;
  if (query_correlation) {
    auto cq = model->transformer->decoder->corr_query_proj->forward(f0);  // [N, C]
    const double scale = 1.0 / std::sqrt(static_cast<double>(cq.size(1)));
    for (int64_t l = 0; l < levels.count(); ++l) {
      std::vector<torch::Tensor> per_frame;
      for (int64_t t = 0; t < T; ++t) {
        const auto& m = frame_features[t].corr_maps[l];  // [C, H_l, W_l], a view of [H_l*W_l, C] rows
        // The maps' rows against the queries as a linear layer's weight:
        // the product then runs where the linear layers do.
        auto rows = m.permute({1, 2, 0}).reshape({-1, m.size(0)});
        per_frame.push_back(linear_rows(rows, cq, torch::Tensor()).t().view({N, m.size(1), m.size(2)}) * scale);
      }
      result.query_correlation.push_back(torch::stack(per_frame, 0));
    }
  }

  lap(timing ? &timing->query_s : nullptr);

  const auto windows = window_schedule(T, S, stride);
  const int64_t gap = cfg.dropout_update_query_between_window > 0 ? content_padding_gap(T) : 1;
  for (size_t wi = 0; wi < windows.size(); ++wi) {
    const Window& w = windows[wi];
    auto u = update.narrow(0, w.head, S);
    if (!u.any().item<bool>()) continue;
    WindowFeatures features;
    for (int64_t s = 0; s < S; ++s) features.push_back(&frame_features[w.head + s]);
    WindowBuffers buffers;
    for (int64_t l = 0; l < D; ++l) {
      buffers.loc_logits.push_back(stack_rows(E[l], w.head, S));
      buffers.vis_logits.push_back(stack_rows(V[l], w.head, S));
    }
    buffers.content = stack_rows(content, w.head, S);
    buffers.initial_content = initial;
    auto out = model->transformer->decoder->forward(buffers.content, buffers.loc_logits[D - 1], u,
                                                    tracking.narrow(0, w.head, S), features, levels, false);
    WindowBuffers updated = updated_window_buffers(model, buffers, out, u, training);
    for (int64_t l = 0; l < D; ++l) {
      put_rows(E[l], w.head, updated.loc_logits[l]);
      put_rows(V[l], w.head, updated.vis_logits[l]);
    }
    put_rows(content, w.head, updated.content);
    // Copy-forward of the window's last frame to the frames not decoded yet.
    if (wi + 1 < windows.size()) {
      for (int64_t t = w.tail + 1; t < T; ++t) {
        for (int64_t l = 0; l < D; ++l) {
          E[l][t] = E[l][w.tail];
          V[l][t] = V[l][w.tail];
        }
        if (w.id % gap == 0) content[t] = content[w.tail];
      }
    }
  }

  for (int64_t l = 0; l < D; ++l) {
    result.loc_logits.push_back(torch::stack(E[l], 0));
    result.vis_logits.push_back(torch::stack(V[l], 0));
  }
  lap(timing ? &timing->windows_s : nullptr);
  return result;
}

}  // namespace taptr
