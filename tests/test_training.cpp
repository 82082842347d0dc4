// Training: the loss of a fixed clip goes down, every trained tensor gets a
// gradient, and a resumed run takes exactly the steps of an uninterrupted one.

#include <cmath>
#include <fstream>
#include <functional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "taptr/evaluation/tapvid_metrics.h"
#include "taptr/io/model_file.h"
#include "taptr/runtime/cpu_kernels.h"
#include "taptr/runtime/error.h"
#include "taptr/runtime/threads.h"
#include "taptr/synthetic/video.h"
#include "taptr/tracking/frame_preprocessing.h"
#include "taptr/tracking/offline_tracker.h"
#include "taptr/tracking/online_tracker.h"
#include "taptr/training/cost_volume_check.h"
#include "taptr/training/decoder_growth.h"
#include "taptr/training/model_init.h"
#include "taptr/training/tracking_loss.h"
#include "taptr/training/trainer.h"
#include "taptr/training/unrolled_tracker.h"
#include "test_common.h"
#include "test_configs.h"

#include <check.h>

namespace {

taptr::ModelConfig test_config() { return taptr_test::tiny_training_config(); }

// A run of the test config on tiny clips, without validation.
taptr::TrainOptions tiny_run_options() {
  taptr::TrainOptions o;
  o.config = test_config();
  o.frames = 8;
  o.points = 6;
  o.accumulate = 1;
  o.val_clips = 0;
  o.validate_every = 0;
  return o;
}

struct Batch {
  torch::Tensor frames, queries, gt, occluded, qframes;
};

Batch make_batch(const taptr::ModelConfig& c, uint64_t seed) {
  taptr::SyntheticVideoOptions o;
  o.frames = 12;
  o.height = c.input_height;
  o.width = c.input_width;
  o.points = 24;
  auto v = taptr::generate_synthetic_video(o, seed);
  auto norm = torch::tensor({1.0f / (o.width - 1), 1.0f / (o.height - 1)});
  Batch b;
  b.frames = taptr::prepare_frames(v.video, o.height, o.width);
  b.queries = torch::cat({v.queries.narrow(1, 0, 1), v.queries.narrow(1, 1, 2) * norm}, 1);
  b.gt = v.tracks * norm;
  b.occluded = v.occluded.to(torch::kBool);
  b.qframes = v.queries.select(1, 0).round().to(torch::kLong);
  return b;
}

// Clips base_seed's 0..n-1 (synthetic_clip_seed), frames x size x size.
std::vector<taptr::SyntheticVideo> synthetic_set(uint64_t base_seed, int n, int64_t frames, int64_t points, int64_t size) {
  std::vector<taptr::SyntheticVideo> set;
  for (int i = 0; i < n; ++i) {
    taptr::SyntheticVideoOptions o;
    o.frames = frames;
    o.points = points;
    o.height = o.width = size;
    set.push_back(taptr::generate_synthetic_video(o, taptr::synthetic_clip_seed(base_seed, static_cast<uint64_t>(i))));
  }
  return set;
}

double loss_of(taptr::TaptrModel& m, const Batch& b) {
  torch::NoGradGuard no_grad;
  auto out = taptr::run_unrolled_windows(m, b.frames, b.queries, false);
  return taptr::tracking_loss(out, b.gt, b.occluded, b.qframes).total.item<double>();
}

}  // namespace


// The training forward (autograd-friendly buffers, the grid_sample paths of
// deformable attention and cost volume) computes what inference computes.
TAPTR_TEST(test_training_forward_equals_inference) {
  auto m = taptr::load_model_file(taptr_test::fixture("tiny-r18.weights.safetensors"));
  auto c = m->config();
  taptr::SyntheticVideoOptions o;
  o.frames = 14;
  o.height = c.input_height;
  o.width = c.input_width;
  o.points = 20;
  auto v = taptr::generate_synthetic_video(o, 11);
  auto frames = taptr::prepare_frames(v.video, o.height, o.width);
  auto norm = torch::tensor({1.0f / (o.width - 1), 1.0f / (o.height - 1)});
  auto queries = torch::cat({v.queries.narrow(1, 0, 1), v.queries.narrow(1, 1, 2) * norm}, 1);
  auto reference = taptr::track_offline(m, frames, queries);
  for (auto& t : taptr::trainable_tensors(m)) t.tensor.requires_grad_(true);
  auto out = taptr::run_unrolled_windows(m, frames, queries, false);
  ck_assert(out.loc_logits.back().requires_grad());
  for (int64_t l = 0; l < c.dec_layers; ++l) {
    const double dl = (out.loc_logits[l].transpose(0, 1) - reference.loc_logits[l]).abs().max().item<double>();
    const double dv = (out.vis_logits[l].transpose(0, 1) - reference.vis_logits[l]).abs().max().item<double>();
    ck_assert_msg(dl < 1e-3 && dv < 1e-3, "layer %lld: location logits differ by %g, visibility by %g", (long long)l, dl, dv);
  }
}
END_TEST

// The shipped default model loads and tracks synthetic clips: it scored
// AJ 70.0 on these three clips when it was shipped (the 20,900-step model
// before it, at 224x224: 67.9; the 20,395-step one, at 192x192: 65.5; the
// 19,400-step one: 65.4; the 18,800-step one, at 160x160: 60.1; the
// 17,900-step one: 59.4, the 14,000-step one: 56.0, the 11,000-step one:
// 49.5); 58 leaves a margin for other CPUs
// and LibTorch versions. Keeping every point at its query position
// scores far less (the static row of docs/benchmarks.md: 5.5 on the first
// set).
TAPTR_TEST(test_default_model_tracks_synthetic_clips) {
  auto m = taptr::load_model_spec("default");
  std::vector<taptr::TapVidMetrics> per_clip;
  for (const auto& v : synthetic_set(4242, 3, 24, 64, 256)) {
    auto tracks = taptr::track_clip_online(m, v.video, v.queries);
    per_clip.push_back(taptr::compute_tapvid_metrics(v.queries.select(1, 0), v.occluded, v.tracks, tracks.occluded,
                                                     tracks.tracks, taptr::EvalMode::First));
  }
  auto mean = taptr::mean_tapvid_metrics(per_clip);
  std::printf("default model on the three clips: AJ %.2f, OA %.2f\n", 100 * mean.average_jaccard,
              100 * mean.occlusion_accuracy);
  ck_assert_msg(100 * mean.average_jaccard > 58.0, "default model: AJ %.2f", 100 * mean.average_jaccard);
  ck_assert_msg(100 * mean.occlusion_accuracy > 50.0, "default model: OA %.2f", 100 * mean.occlusion_accuracy);
}
END_TEST

namespace {

// Mean AJ ('first' mode, x100) on `clips` of two ways of refining. The
// refinement moves positions only: the occlusion flags must stay the same,
// and some point must move.
std::pair<double, double> aj_of_two_refinements(taptr::TaptrModel& m, const std::vector<taptr::SyntheticVideo>& clips,
                                                const taptr::ClipOptions& first, const taptr::ClipOptions& second) {
  std::vector<taptr::TapVidMetrics> a_metrics, b_metrics;
  for (const auto& v : clips) {
    auto a = taptr::track_clip_online(m, v.video, v.queries, first);
    auto b = taptr::track_clip_online(m, v.video, v.queries, second);
    ck_assert_msg(torch::equal(a.occluded, b.occluded), "refinement changed occlusion flags");
    ck_assert_msg(!torch::equal(a.tracks, b.tracks), "refinement moved no point");
    const auto q = v.queries.select(1, 0);
    a_metrics.push_back(taptr::compute_tapvid_metrics(q, v.occluded, v.tracks, a.occluded, a.tracks, taptr::EvalMode::First));
    b_metrics.push_back(taptr::compute_tapvid_metrics(q, v.occluded, v.tracks, b.occluded, b.tracks, taptr::EvalMode::First));
  }
  return {100 * taptr::mean_tapvid_metrics(a_metrics).average_jaccard,
          100 * taptr::mean_tapvid_metrics(b_metrics).average_jaccard};
}

// The same, without and with the sub-pixel refinement (its positions: without
// the visibility check, which changes flags, and without the correction
// feedback, through which the model's own flags change).
std::pair<double, double> aj_without_and_with_refinement(taptr::TaptrModel& m,
                                                         const std::vector<taptr::SyntheticVideo>& clips,
                                                         taptr::ClipOptions options) {
  options.visibility_check = false;
  options.correction_feedback = false;
  taptr::ClipOptions refined = options;
  options.subpixel_refinement = false;
  refined.subpixel_refinement = true;
  return aj_of_two_refinements(m, clips, options, refined);
}

std::vector<taptr::SyntheticVideo> synthetic_clips_of_size(uint64_t seed, int n, int64_t height, int64_t width) {
  std::vector<taptr::SyntheticVideo> clips;
  for (int i = 0; i < n; ++i) {
    taptr::SyntheticVideoOptions o;
    o.frames = 24;
    o.points = 64;
    o.height = height;
    o.width = width;
    clips.push_back(taptr::generate_synthetic_video(o, taptr::synthetic_clip_seed(seed, static_cast<uint64_t>(i))));
  }
  return clips;
}

}  // namespace

namespace {

// A clip streamed live through the online tracker (points join at their
// query frames), with a cut (continue_after_cut) just before frame `cut`,
// or none (-1). Returns tracks [N, T, 2], NaN where nothing was reported.
torch::Tensor stream_with_cut(taptr::TaptrModel& m, const taptr::SyntheticVideo& v, int64_t cut) {
  torch::InferenceMode inference;
  const int64_t T = v.video.size(0), H = v.video.size(1), W = v.video.size(2), N = v.queries.size(0);
  taptr::OnlineOptions o;
  o.stream_length = -1;
  o.input_height = H;
  o.input_width = W;
  taptr::OnlineTracker tracker(m, o);
  auto tracks = torch::full({N, T, 2}, NAN);
  auto acc = tracks.accessor<float, 3>();
  auto collect = [&](const std::vector<taptr::FrameResult>& results) {
    for (const auto& r : results)
      for (const auto& p : r.points) {
        acc[p.id][r.index][0] = static_cast<float>(p.x);
        acc[p.id][r.index][1] = static_cast<float>(p.y);
      }
  };
  for (int64_t t = 0; t < T; ++t) {
    for (int64_t n = 0; n < N; ++n)
      if (std::llround(v.queries[n][0].item<double>()) == t)
        tracker.add_point_with_id(n, t, v.queries[n][1].item<double>(), v.queries[n][2].item<double>(), W, H);
    if (t == cut) collect(tracker.continue_after_cut());
    collect(tracker.push(v.video[t], t));
  }
  collect(tracker.finish());
  return tracks;
}

}  // namespace

// A cut where the footage has none (a new frame size, a gap in a live
// stream): after it, the points go on from their last positions with their
// query appearance. Accuracy after the cut, over the visible frames of
// points queried before it, against an uncut run of the same clips: within
// 4 px of the truth 83.8 % cut against 88.5 % uncut when written; the test
// allows 8 points less. With the appearance sampled again at the last
// position (hidden points take their occluder's) it was 52.3 %; points
// started again from their query positions, or a wrong scale across the
// cut, score lower still.
TAPTR_TEST(test_cut_keeps_accuracy) {
  auto m = taptr::load_model_spec("default");
  const int64_t cut = 12;
  double within[2] = {0, 0}, count = 0;
  for (const auto& v : synthetic_set(4242, 3, 24, 64, 256)) {
    const auto qframe = v.queries.select(1, 0).round().to(torch::kLong);
    const auto truth = v.tracks;  // [N, T, 2]
    const auto frames = torch::arange(v.video.size(0)).unsqueeze(0);
    const auto scored = (qframe.unsqueeze(1) < cut) & (frames >= cut) & ~v.occluded.to(torch::kBool);  // [N, T]
    count += scored.sum().item<double>();
    for (int run = 0; run < 2; ++run) {
      const auto tracks = stream_with_cut(m, v, run == 0 ? -1 : cut);
      const auto err = (tracks - truth).norm(2, -1);  // NaN (never reported) counts as a miss
      within[run] += ((err < 4) & scored).sum().item<double>();
    }
  }
  ck_assert(count > 100);
  const double uncut = 100 * within[0] / count, with_cut = 100 * within[1] / count;
  std::printf("after a cut at frame %lld: %.1f %% within 4 px (uncut %.1f %%, %.0f visible point-frames)\n",
              (long long)cut, with_cut, uncut, count);
  ck_assert_msg(with_cut >= uncut - 8, "after the cut %.1f %% within 4 px, uncut %.1f %%", with_cut, uncut);
}
END_TEST

// Sub-pixel refinement (taptr/tracking/subpixel_refinement.h) on the shipped model's
// tracks. AJ when it was added, and the gain asserted (a margin below it):
//   the three clips above: 81.6 against 70.0 (+8.7 on the report's first
//   set, docs/online-tracker.md); a gain of 5;
//   frames of another size and shape than the model input (320x224 against
//   256x256: positions go to the refinement's images and back per axis;
//   wider than the input, so refined at the frame's size too): 82.9 against
//   69.2 (80.5 refined at the model input only); a gain of 3;
//   low-latency mode (each frame from its first window): 76.6 against 65.3;
//   a gain of 3;
//   frames twice the model input (512x512): the second alignment at the
//   frame's size against the model input's alone, 73.0 against 67.9; a gain of 3.
TAPTR_TEST(test_refinement_sharpens_the_default_model) {
  auto m = taptr::load_model_spec("default");
  const auto clips = synthetic_set(4242, 3, 24, 64, 256);
  const auto [plain, refined] = aj_without_and_with_refinement(m, clips, {});
  std::printf("default model on the three clips: AJ %.2f, refined %.2f\n", plain, refined);
  ck_assert_msg(refined > plain + 5.0, "refinement: AJ %.2f against %.2f", refined, plain);

  const auto wide = synthetic_clips_of_size(4343, 2, 224, 320);
  const auto [wide_plain, wide_refined] = aj_without_and_with_refinement(m, wide, {});
  std::printf("default model on two 320x224 clips: AJ %.2f, refined %.2f\n", wide_plain, wide_refined);
  ck_assert_msg(wide_refined > wide_plain + 3.0, "refinement at 320x224: AJ %.2f against %.2f", wide_refined, wide_plain);

  taptr::ClipOptions low;
  low.low_latency = true;
  const auto [low_plain, low_refined] = aj_without_and_with_refinement(m, clips, low);
  std::printf("default model on the three clips, low-latency: AJ %.2f, refined %.2f\n", low_plain, low_refined);
  ck_assert_msg(low_refined > low_plain + 3.0, "refinement, low-latency: AJ %.2f against %.2f", low_refined, low_plain);

  const auto large = synthetic_clips_of_size(4444, 2, 512, 512);
  taptr::ClipOptions input_only, frame_size;
  input_only.subpixel_refinement = frame_size.subpixel_refinement = true;
  input_only.visibility_check = frame_size.visibility_check = false;
  input_only.correction_feedback = frame_size.correction_feedback = false;
  input_only.subpixel_refinement_at_frame_size = false;
  const auto [at_input, at_frame] = aj_of_two_refinements(m, large, input_only, frame_size);
  std::printf("default model on two 512x512 clips, refined at the input: AJ %.2f, then at the frame size %.2f\n",
              at_input, at_frame);
  ck_assert_msg(at_frame > at_input + 3.0, "refinement at 512x512: AJ %.2f against %.2f", at_frame, at_input);
}
END_TEST

// The shipped model's cost volume locates points far better than at the
// training initialisation (the matching loss, docs/training.md): level 0
// measured 0.841 here when it was shipped, at its 256x256 input (64x64
// cells; 0.036 at initialisation); the 20,900-step model before it, at
// 224x224 (56x56 cells): 0.827; the 192x192 models before it (48x48 cells): 0.740 for the
// 20,395-step one, 0.728 for the 19,400-step one, 0.061 at initialisation;
// the 160x160 ones (40x40 cells): the 18,800-step model 0.796, the 17,900-step
// one: 0.804, the 14,000-step one: 0.792; 0.071 at initialisation).
TAPTR_TEST(test_default_model_cost_volume_matches) {
  auto m = taptr::load_model_spec("default");
  ck_assert_int_eq(m->config().input_height, m->config().input_width);
  auto clips = synthetic_set(5000, 2, 16, 48, m->config().input_height);
  taptr::TaptrModel init(m->config());
  taptr::initialize_for_training(init, 0);
  const double trained = taptr::check_cost_volume(m, clips).levels.at(0).peak_within_cell;
  const double start = taptr::check_cost_volume(init, clips).levels.at(0).peak_within_cell;
  std::printf("level-0 peak within one cell: %.3f (initialisation %.3f)\n", trained, start);
  ck_assert_msg(trained > 0.65 && trained > start + 0.2, "level-0 peak within one cell: %.3f (initialisation %.3f)",
                trained, start);
}
END_TEST

TAPTR_TEST(test_loss_decreases_on_a_fixed_clip) {
  auto c = test_config();
  taptr::TaptrModel m(c);
  taptr::initialize_for_training(m, 1);
  auto b = make_batch(c, 7);
  std::vector<torch::Tensor> params;
  for (auto& t : taptr::trainable_tensors(m)) params.push_back(t.tensor.requires_grad_(true));
  torch::optim::AdamW opt(params, torch::optim::AdamWOptions(2e-3));
  const double before = loss_of(m, b);
  ck_assert(std::isfinite(before) && before > 0);
  for (int i = 0; i < 10; ++i) {
    opt.zero_grad();
    auto out = taptr::run_unrolled_windows(m, b.frames, b.queries, true);
    taptr::tracking_loss(out, b.gt, b.occluded, b.qframes).total.backward();
    torch::nn::utils::clip_grad_norm_(params, 1.0);
    opt.step();
  }
  const double after = loss_of(m, b);
  ck_assert_msg(after < 0.8 * before, "loss %.5f -> %.5f", before, after);
}
END_TEST

TAPTR_TEST(test_every_trained_tensor_gets_a_gradient) {
  auto c = test_config();
  taptr::TaptrModel m(c);
  taptr::initialize_for_training(m, 2);
  auto b = make_batch(c, 8);
  auto trainable = taptr::trainable_tensors(m);
  std::vector<torch::Tensor> params;
  for (auto& t : trainable) params.push_back(t.tensor.requires_grad_(true));
  // One step first: at the official initialisation the deformable
  // attention's offset and weight projections are zero, so what feeds only
  // them (the level embedding) has a zero gradient until they move.
  torch::optim::AdamW opt(params, torch::optim::AdamWOptions(1e-3));
  for (int i = 0; i < 2; ++i) {
    opt.zero_grad();
    auto out = taptr::run_unrolled_windows(m, b.frames, b.queries, true);
    taptr::tracking_loss(out, b.gt, b.occluded, b.qframes).total.backward();
    if (i == 0) opt.step();
  }
  // As in the official criterion, only the last layer's visibility head has
  // a loss: the other layers' class heads get no gradient.
  const std::string last_cls = "class_embed." + std::to_string(c.dec_layers - 1) + ".";
  int checked = 0;
  for (auto& t : trainable) {
    const bool unused = t.name.find("class_embed.") != std::string::npos && t.name.find(last_cls) == std::string::npos;
    if (unused) continue;
    ck_assert_msg(t.tensor.grad().defined(), "%s has no gradient", t.name.c_str());
    const double norm = t.tensor.grad().norm().item<double>();
    ck_assert_msg(std::isfinite(norm) && norm > 0, "%s: gradient norm %g", t.name.c_str(), norm);
    ++checked;
  }
  ck_assert_int_gt(checked, 50);
  // The aliased heads are trained once, under their first name.
  std::set<std::string> names;
  for (auto& t : trainable) names.insert(t.name);
  ck_assert(names.count("transformer.decoder.bbox_embed.0.layers.0.weight") + names.count("bbox_embed.0.layers.0.weight") == 1);
}
END_TEST

// A deeper decoder started from a trained one: the trained layers keep
// their weights and outputs, the added layer copies the last one (and goes
// on refining), and a run started with --init begins from those weights.
TAPTR_TEST(test_deeper_decoder_from_a_trained_model) {
  auto c = test_config();
  auto trained = taptr::random_model(c, 5);
  auto deeper_config = c;
  deeper_config.dec_layers = c.dec_layers + 1;
  taptr::TaptrModel deeper(deeper_config);
  taptr::copy_into_deeper_decoder(trained, deeper);
  auto params = deeper->named_parameters(true);
  auto from = trained->named_parameters(true);
  const std::string added = std::to_string(c.dec_layers), last = std::to_string(c.dec_layers - 1);
  int copies = 0;
  for (const auto& p : params) {
    std::string name = p.key();
    for (const std::string list : {"decoder.layers.", "bbox_embed.", "class_embed."}) {
      const auto at = name.find(list + added + ".");
      if (at != std::string::npos) name.replace(at + list.size(), added.size(), last), ++copies;
    }
    ck_assert_msg(from.contains(name), "%s has no source %s", p.key().c_str(), name.c_str());
    ck_assert_msg(torch::equal(p.value(), from[name]), "%s differs from %s", p.key().c_str(), name.c_str());
  }
  int last_layer_tensors = 0;
  for (const auto& p : from)
    for (const std::string list : {"decoder.layers.", "bbox_embed.", "class_embed."})
      if (p.key().find(list + last + ".") != std::string::npos) ++last_layer_tensors;
  ck_assert_msg(copies > 0 && copies == last_layer_tensors, "%d tensors of the added layer for %d of the last one", copies,
                last_layer_tensors);

  // One window: the first layers give the trained model's output exactly.
  auto b = make_batch(c, 21);
  auto frames = b.frames.narrow(0, 0, c.sliding_window_size);
  auto queries = b.queries.index({b.queries.select(1, 0) < 1});
  {
    torch::NoGradGuard no_grad;
    auto t_out = taptr::track_offline(trained, frames, queries);
    auto d_out = taptr::track_offline(deeper, frames, queries);
    ck_assert_int_eq(d_out.loc_logits.size(), c.dec_layers + 1);
    for (int l = 0; l < c.dec_layers; ++l)
      ck_assert_msg(torch::allclose(t_out.loc_logits[l], d_out.loc_logits[l], 1e-5, 1e-5), "layer %d changed", l);
    ck_assert_msg(!torch::allclose(d_out.loc_logits[c.dec_layers], d_out.loc_logits[c.dec_layers - 1]),
                  "the added layer does not refine");
  }

  auto refused = [&](taptr::ModelConfig other) {
    taptr::TaptrModel m(other);
    try {
      taptr::copy_into_deeper_decoder(trained, m);
    } catch (const taptr::Error&) {
      return true;
    }
    return false;
  };
  auto wider = deeper_config;
  wider.hidden_dim = 64;
  ck_assert_msg(refused(wider), "a wider model was accepted");
  auto shallower = c;
  shallower.dec_layers = c.dec_layers - 1;
  ck_assert_msg(refused(shallower), "a shallower decoder was accepted");

  // A training run started from the model file.
  const std::string root = taptr_test::scratch_dir("training-init");
  std::system(("rm -rf '" + root + "/run'").c_str());
  taptr::save_model_file(root + "/trained.safetensors", trained);
  taptr::TrainOptions o = tiny_run_options();
  o.config = deeper_config;
  o.init_weights = root + "/trained.safetensors";
  o.steps = 1;
  taptr::Trainer t(o, root + "/run");
  auto start = t.model()->named_parameters(true);
  for (const auto& p : params) ck_assert_msg(torch::equal(p.value(), start[p.key()]), "%s not initialised from the file", p.key().c_str());
  ck_assert_msg(std::isfinite(t.train_step().loss), "no finite loss");
}
END_TEST

TAPTR_TEST(test_warmup_raises_the_rates_linearly) {
  const std::string root = taptr_test::scratch_dir("training-warmup");
  taptr::TrainOptions o = tiny_run_options();
  o.steps = 5;
  o.warmup_steps = 3;
  o.lr = 1e-3;
  o.checkpoint_every = 1000;
  taptr::Trainer t(o, root + "/run");
  const double want[] = {0.25e-3, 0.5e-3, 0.75e-3, 1e-3, 1e-3};
  for (double w : want) {
    const auto s = t.train_step();
    ck_assert_msg(std::fabs(s.lr - w) < 1e-12, "step %lld: rate %g, want %g", (long long)s.step, s.lr, w);
  }
  t.save_checkpoint();
  ck_assert_int_eq(taptr::Json::parse(taptr_test::slurp(root + "/run/trainer.json")).at("options").at("warmup_steps").as_int(), 3);
}
END_TEST

TAPTR_TEST(test_resume_takes_the_same_steps) {
  const std::string root = taptr_test::scratch_dir("training-resume");
  std::system(("rm -rf '" + root + "/a' '" + root + "/b'").c_str());
  taptr::TrainOptions o = tiny_run_options();
  o.points = 12;
  o.accumulate = 2;
  o.checkpoint_every = 1000;
  o.seed = 3;
  o.ema_decay = 0.5;  // so that three steps move the EMA weights measurably
  o.augmentation.paste_probability = 0.5;  // the optional augmentations resume too
  o.augmentation.blur_probability = 0.5;
  o.augmentation.panning_probability = 0.5;
  o.lr_drop_steps = {2};
  o.steps = 3;
  std::vector<torch::Tensor> straight, resumed;
  {
    taptr::Trainer t(o, root + "/a");
    while (t.step() < 3) t.train_step();
    for (auto& p : t.ema_model()->named_parameters(true)) straight.push_back(p.value().detach().clone());
  }
  {
    o.steps = 2;
    taptr::Trainer t(o, root + "/b");
    while (t.step() < 2) t.train_step();
    t.save_checkpoint();
  }
  {
    o.steps = 3;
    taptr::Trainer t(o, root + "/b");
    ck_assert(t.resumed());
    ck_assert_int_eq(t.step(), 2);
    t.train_step();
    for (auto& p : t.ema_model()->named_parameters(true)) resumed.push_back(p.value().detach().clone());
  }
  ck_assert_int_eq(straight.size(), resumed.size());
  double max_diff = 0;
  for (size_t i = 0; i < straight.size(); ++i) max_diff = std::max(max_diff, (straight[i] - resumed[i]).abs().max().item<double>());
  ck_assert_msg(max_diff < 1e-6, "resumed run differs by %g", max_diff);
  // And training moved the weights at all.
  taptr::TaptrModel fresh(o.config);
  taptr::initialize_for_training(fresh, o.seed);
  double moved = 0;
  auto fp = fresh->named_parameters(true);
  for (size_t i = 0; i < straight.size(); ++i) moved = std::max(moved, (straight[i] - fp[i].value()).abs().max().item<double>());
  ck_assert_msg(moved > 1e-6, "three steps did not change the EMA weights");
  // A later stage with longer clips, fewer points, other augmentation and
  // another input size: the change is used and kept by the checkpoint.
  {
    taptr::Trainer t(o, root + "/b");  // resumes at step 2
    ck_assert(t.options().augmentation.paste_probability == 0.5 && t.options().augmentation.blur_probability == 0.5);
    ck_assert(t.options().augmentation.panning_probability == 0.5);
    t.set_clip_size(10, 7, 12);
    t.set_augmentation_probabilities(0.25, 0, 1);
    t.set_input_size(96, 80);
    t.set_matching_loss(0.5);
    const auto s = t.train_step();
    ck_assert_msg(std::isfinite(s.loss), "no finite loss at 96x80");
    t.save_checkpoint();
    t.export_model(root + "/b-export.safetensors");
  }
  ck_assert_int_eq(taptr::load_model_file(root + "/b-export.safetensors")->config().input_height, 96);
  ck_assert_int_eq(taptr::load_model_file(root + "/b-export.safetensors")->config().input_width, 80);
  {
    taptr::Trainer t(o, root + "/b");
    ck_assert_int_eq(t.step(), 3);
    ck_assert_int_eq(t.options().frames, 10);
    ck_assert_int_eq(t.options().points, 7);
    ck_assert_int_eq(t.options().alternate_frames, 12);
    // Half of the steps on each length: the odd ones on the alternate.
    ck_assert_int_eq(t.clip_frames(3), 12);
    ck_assert_int_eq(t.clip_frames(4), 10);
    ck_assert(t.options().augmentation.paste_probability == 0.25 && t.options().augmentation.blur_probability == 0);
    ck_assert(t.options().augmentation.panning_probability == 1);
    ck_assert_int_eq(t.options().config.input_height, 96);
    ck_assert_int_eq(t.ema_model()->config().input_width, 80);
    ck_assert_int_eq(t.model()->config().input_height, 96);
    ck_assert(t.options().matching_loss == 0.5);
    auto refused = [](const std::function<void()>& change) {
      try {
        change();
      } catch (const taptr::Error&) {
        return true;
      }
      return false;
    };
    ck_assert_msg(refused([&] { t.set_input_size(16, 16); }), "an input size of 16x16 was accepted");
    ck_assert_int_eq(t.ema_model()->config().input_height, 96);
    ck_assert_msg(refused([&] { t.set_augmentation_probabilities(1.5, 0, 0); }), "a paste probability of 1.5 was accepted");
    ck_assert_msg(refused([&] { t.set_augmentation_probabilities(0, 0, -0.5); }), "a panning probability of -0.5 was accepted");
    ck_assert_msg(refused([&] { t.set_clip_size(o.config.sliding_window_size - 1, 7, 0); }),
                  "clips shorter than a window were accepted");
    ck_assert_msg(refused([&] { t.set_clip_size(10, 7, o.config.sliding_window_size - 1); }),
                  "alternate clips shorter than a window were accepted");
    ck_assert_int_eq(t.options().alternate_frames, 12);
    t.set_clip_size(10, 7, 0);
    ck_assert_int_eq(t.clip_frames(3), 10);
    ck_assert_msg(refused([&] { t.set_matching_loss(-1); }), "a negative matching-loss weight was accepted");
  }
}
END_TEST

// A non-finite value (here a NaN weight, so NaN sampling locations and loss)
// skips the update instead of reaching the backward pass (where LibTorch's
// grid_sample backward writes out of bounds for NaN locations): the step is
// counted, no weight or EMA weight changes, and
// after five such steps in a row the run stops with a clear message. A
// finite step in between resets the count.
TAPTR_TEST(test_non_finite_loss_skips_the_update) {
  const std::string root = taptr_test::scratch_dir("training-non-finite");
  taptr::TrainOptions o = tiny_run_options();
  o.steps = 20;
  taptr::Trainer t(o, root + "/run");
  auto first = t.train_step();
  ck_assert(!first.skipped && std::isfinite(first.loss) && first.grad_norm > 0);
  torch::Tensor bad;
  for (auto& p : t.model()->named_parameters())
    if (p.key() == "input_proj.0.0.bias") bad = p.value();
  ck_assert(bad.defined());
  auto snapshot = [&] {
    std::vector<torch::Tensor> v;
    for (auto& p : t.model()->parameters()) v.push_back(p.detach().clone());
    for (auto& p : t.ema_model()->parameters()) v.push_back(p.detach().clone());
    return v;
  };
  const float kept = bad.detach()[0].item<float>();
  { torch::NoGradGuard ng; bad[0] = std::nanf(""); }
  auto before = snapshot();
  for (int i = 0; i < 4; ++i) {
    auto s = t.train_step();
    ck_assert_msg(s.skipped && !std::isfinite(s.loss) && !s.skip_reason.empty(), "step %lld was not skipped",
                  (long long)s.step);
    ck_assert_int_eq(s.step, 2 + i);
  }
  auto after = snapshot();
  for (size_t i = 0; i < before.size(); ++i)
    ck_assert(torch::equal(torch::nan_to_num(before[i]), torch::nan_to_num(after[i])));
  { torch::NoGradGuard ng; bad[0] = kept; }
  ck_assert(!t.train_step().skipped);  // resets the count
  { torch::NoGradGuard ng; bad[0] = std::nanf(""); }
  std::string message;
  for (int i = 0; i < 5 && message.empty(); ++i) {
    try {
      t.train_step();
    } catch (const taptr::Error& e) {
      message = e.what();
      ck_assert_int_eq(i, 4);
    }
  }
  ck_assert_msg(message.find("diverged") != std::string::npos && message.find("5 steps in a row") != std::string::npos,
                "message: %s", message.c_str());
}
END_TEST

// A checkpoint whose files come from different steps (the process stopped
// while saving) is refused with a clear message, not resumed; the log loses
// the lines after the checkpoint's step.
TAPTR_TEST(test_incomplete_checkpoint_and_log_trim) {
  const std::string root = taptr_test::scratch_dir("training-incomplete");
  taptr::TrainOptions o = tiny_run_options();
  o.steps = 2;
  const std::string dir = root + "/run";
  {
    taptr::Trainer t(o, dir);
    t.train_step();
    t.save_checkpoint();
    std::system(("cp '" + dir + "/model.safetensors' '" + root + "/model-step1.safetensors'").c_str());
    t.train_step();
    t.save_checkpoint();
  }
  { taptr::Trainer t(o, dir); ck_assert_int_eq(t.step(), 2); }  // complete: resumes
  std::system(("cp '" + root + "/model-step1.safetensors' '" + dir + "/model.safetensors'").c_str());
  std::string message;
  try {
    taptr::Trainer t(o, dir);
  } catch (const taptr::Error& e) {
    message = e.what();
  }
  ck_assert_msg(message.find("incomplete checkpoint") != std::string::npos &&
                    message.find("step 1") != std::string::npos,
                "mixed checkpoint not refused: \"%s\"", message.c_str());

  const std::string log = root + "/train-log.csv";
  std::ofstream(log) << "step,loss\n1,0.5\n2,0.4\n3,0.3\n4,0.2\n5,0.";
  ck_assert_int_eq(taptr::trim_training_log(log, 2), 3);
  const std::string trimmed = taptr_test::slurp(log);
  ck_assert_str_eq(trimmed.c_str(), "step,loss\n1,0.5\n2,0.4\n");
  ck_assert_int_eq(taptr::trim_training_log(log, 2), 0);
  ck_assert_int_eq(taptr::trim_training_log(root + "/absent.csv", 2), 0);
}
END_TEST

// The matching loss on a hand-made correlation: one level of 3 x 3 cells,
// one point queried on frame 0.
TAPTR_TEST(test_matching_loss_values) {
  const double a = 2.0;
  auto corr = torch::zeros({4, 1, 3, 3});
  corr.index_put_({torch::indexing::Slice(), 0, 1, 1}, a);  // every frame peaks at the centre cell
  // Frame 0: the query frame (not counted); 1: the truth on the centre cell;
  // 2: halfway between the centre and the right cell; 3: occluded.
  auto gt = torch::tensor({0.5f, 0.5f, 0.5f, 0.5f, 0.75f, 0.5f, 0.0f, 0.0f}).view({1, 4, 2});
  auto occluded = torch::tensor({false, false, false, true}).view({1, 4});
  auto qframes = torch::zeros({1}, torch::kLong);
  const double log_z = std::log(std::exp(a) + 8);
  const double centre = -(a - log_z), right = -(0 - log_z);
  const double expected = (centre + 0.5 * centre + 0.5 * right) / 2;
  const double got = taptr::matching_loss({corr}, gt, occluded, qframes).item<double>();
  ck_assert_msg(std::abs(got - expected) < 1e-5, "matching loss %.6f, expected %.6f", got, expected);
  // A second, coarser level: the truth at the first level's cell (1, 1) is
  // at (0.5, 0.5) there, spread over its four cells.
  auto coarse = torch::zeros({4, 1, 2, 2});
  const double both = taptr::matching_loss({corr, coarse}, gt, occluded, qframes).item<double>();
  ck_assert_msg(std::abs(both - (expected + std::log(4.0)) / 2) < 1e-5, "two levels: %.6f", both);
  // Off by default; on, it is part of the total.
  taptr::UnrolledOutput out;
  out.loc_logits = {torch::zeros({4, 1, 4})};
  out.vis_logits = {torch::zeros({4, 1, 3})};
  out.query_correlation = {corr};
  auto off = taptr::tracking_loss(out, gt, occluded, qframes);
  taptr::TrackingLossWeights w;
  w.matching = 3;
  auto on = taptr::tracking_loss(out, gt, occluded, qframes, w);
  ck_assert(off.matching.item<double>() == 0);
  ck_assert(std::abs(on.total.item<double>() - off.total.item<double>() - 3 * expected) < 1e-4);
}
END_TEST

// Alone, the matching loss trains the backbone and lowers itself on a fixed clip.
TAPTR_TEST(test_matching_loss_trains_the_features) {
  auto c = test_config();
  taptr::TaptrModel m(c);
  taptr::initialize_for_training(m, 4);
  auto b = make_batch(c, 9);
  std::vector<torch::Tensor> params;
  for (auto& t : taptr::trainable_tensors(m)) params.push_back(t.tensor.requires_grad_(true));
  taptr::TrackingLossWeights w;
  w.location = 0;
  w.visibility = 0;
  w.matching = 1;
  auto matching_of = [&] {
    torch::NoGradGuard no_grad;
    auto out = taptr::run_unrolled_windows(m, b.frames, b.queries, false, true);
    ck_assert_int_eq(out.query_correlation.size(), c.num_feature_levels);
    return taptr::tracking_loss(out, b.gt, b.occluded, b.qframes, w).total.item<double>();
  };
  const double before = matching_of();
  torch::optim::AdamW opt(params, torch::optim::AdamWOptions(2e-3));
  for (int i = 0; i < 10; ++i) {
    opt.zero_grad();
    auto out = taptr::run_unrolled_windows(m, b.frames, b.queries, true, true);
    taptr::tracking_loss(out, b.gt, b.occluded, b.qframes, w).total.backward();
    if (i == 0) {
      auto g = m->backbone->named_parameters(true).front().value().grad();
      ck_assert(g.defined() && g.norm().item<double>() > 0);
    }
    torch::nn::utils::clip_grad_norm_(params, 1.0);
    opt.step();
  }
  const double after = matching_of();
  ck_assert_msg(after < 0.9 * before, "matching loss %.5f -> %.5f", before, after);
}
END_TEST

// The long validation set: fixed clips of the given length, kept by the
// checkpoint, changed when a later stage asks for it; the log of an older
// run gets its columns.
TAPTR_TEST(test_long_validation_set) {
  const std::string root = taptr_test::scratch_dir("training-long-validation");
  std::system(("rm -rf '" + root + "/run'").c_str());
  taptr::TrainOptions o = tiny_run_options();
  o.steps = 1;
  o.val_long_clips = 1;
  o.val_long_frames = 20;
  const std::string dir = root + "/run";
  auto same = [](const taptr::Trainer::Validation& a, const taptr::Trainer::Validation& b) {
    return a.aj == b.aj && a.davg == b.davg && a.oa == b.oa;
  };
  taptr::Trainer::Validation first;
  {
    taptr::Trainer t(o, dir);
    ck_assert(t.has_long_validation());
    first = t.validate_long();
    ck_assert_msg(first.aj >= 0 && first.aj <= 100 && first.oa >= 0 && first.oa <= 100, "AJ %g OA %g", first.aj,
                  first.oa);
    ck_assert(same(first, t.validate_long()));
    t.save_checkpoint();
  }
  {
    o.val_long_clips = 0;  // a resumed run keeps the checkpoint's set
    taptr::Trainer t(o, dir);
    ck_assert(t.resumed());
    ck_assert_int_eq(t.options().val_long_clips, 1);
    ck_assert_int_eq(t.options().val_long_frames, 20);
    ck_assert(same(first, t.validate_long()));
    t.set_long_validation(1, 40);
    ck_assert_msg(!same(first, t.validate_long()), "40-frame clips scored like 20-frame ones");
    bool refused = false;
    try {
      t.set_long_validation(1, o.config.sliding_window_size - 1);
    } catch (const taptr::Error&) {
      refused = true;
    }
    ck_assert_msg(refused, "long validation clips shorter than a window were accepted");
    ck_assert_int_eq(t.options().val_long_frames, 40);
    t.set_long_validation(0, 40);
    ck_assert(!t.has_long_validation());
    t.save_checkpoint();
  }
  {
    taptr::Trainer t(o, dir);
    ck_assert(!t.has_long_validation());
  }
  // taptr-train --validate-only scores the checkpoint on the sets asked for
  // and leaves the checkpoint as it was.
  if (const char* tool = std::getenv("TAPTR_TRAIN")) {
    const std::string state = taptr_test::slurp(dir + "/trainer.json");
    auto r = taptr_test::run_tool(tool, "--out '" + dir + "' --validate-only --val-long-clips 1 --val-long-frames 20 --threads 2",
                                  root);
    char want[128];
    std::snprintf(want, sizeof want, "step 0: long validation (1 x 20 frames) AJ %.2f  delta_avg %.2f  OA %.2f", first.aj,
                  first.davg, first.oa);
    ck_assert_msg(r.status == 0 && r.out.find(want) != std::string::npos, "status %d, output: %s %s", r.status,
                  r.out.c_str(), r.err.c_str());
    ck_assert(taptr_test::slurp(dir + "/trainer.json") == state);
    auto missing = taptr_test::run_tool(tool, "--out '" + root + "/absent' --validate-only", root);
    ck_assert_msg(missing.status != 0 && taptr_test::count_lines(missing.err) == 1 &&
                      missing.err.find("needs a checkpoint") != std::string::npos,
                  "status %d, stderr: %s", missing.status, missing.err.c_str());
    ck_assert(!taptr_test::exists(root + "/absent"));
    // Out-of-range or non-numeric option values: one line naming the option,
    // nothing created.
    for (const char* bad : {"--lr -1", "--ema-decay 2", "--paste-probability 1.5", "--panning-probability -1",
                            "--max-minutes x", "--clip-norm nan"}) {
      auto r = taptr_test::run_tool(tool, "--out '" + root + "/absent' " + bad, root);
      const std::string flag = std::string(bad).substr(0, std::string(bad).find(' '));
      ck_assert_msg(r.status != 0 && taptr_test::count_lines(r.err) == 1 && r.err.find(flag + " expects a number") != std::string::npos,
                    "%s: status %d, stderr: %s", bad, r.status, r.err.c_str());
      ck_assert(!taptr_test::exists(root + "/absent"));
    }
    // --official-augmentation sets the three official probabilities; one of
    // them given on resumption changes only itself.
    const std::string official = root + "/official";
    std::system(("rm -rf '" + official + "'").c_str());
    const std::string run = "--out '" + official + "' --steps 0 --validate-every 0 --threads 1 ";
    auto made = taptr_test::run_tool(tool, run + "--official-augmentation", root);
    ck_assert_msg(made.status == 0, "status %d, stderr: %s", made.status, made.err.c_str());
    auto recorded = [&] {
      auto j = taptr::Json::parse(taptr_test::slurp(official + "/trainer.json")).at("options").at("augmentation");
      return std::vector<double>{j.at("paste_probability").as_number(), j.at("blur_probability").as_number(),
                                 j.at("panning_probability").as_number()};
    };
    ck_assert(recorded() == (std::vector<double>{0.5, 0.25, 1}));
    auto resumed = taptr_test::run_tool(tool, run + "--panning-probability 0", root);
    ck_assert_msg(resumed.status == 0, "status %d, stderr: %s", resumed.status, resumed.err.c_str());
    ck_assert(recorded() == (std::vector<double>{0.5, 0.25, 0}));
    // The clip shares too: each one given on resumption changes only itself.
    auto shares = [&] {
      auto j = taptr::Json::parse(taptr_test::slurp(official + "/trainer.json")).at("options");
      return std::vector<double>{j.at("first_visible_queries").as_number(), j.at("crossing_clips").as_number(),
                                 j.at("ground_crossings").as_number(), j.at("still_camera_clips").as_number(),
                                 j.at("moving_crossings").as_number()};
    };
    ck_assert(shares() == (std::vector<double>{0, 0.3, 0, 0.15, 0}));
    auto reshared = taptr_test::run_tool(tool, run + "--crossing-clips 0.15 --first-visible-queries 0.6", root);
    ck_assert_msg(reshared.status == 0, "status %d, stderr: %s", reshared.status, reshared.err.c_str());
    ck_assert_msg(reshared.err.find("--crossing-clips") == std::string::npos &&
                      reshared.err.find("--first-visible-queries") == std::string::npos,
                  "stderr: %s", reshared.err.c_str());
    ck_assert(shares() == (std::vector<double>{0.6, 0.15, 0, 0.15, 0}));
    auto still = taptr_test::run_tool(tool, run + "--still-camera-clips 0", root);
    ck_assert_msg(still.status == 0, "status %d, stderr: %s", still.status, still.err.c_str());
    ck_assert(shares() == (std::vector<double>{0.6, 0.15, 0, 0, 0}));
    auto moving = taptr_test::run_tool(tool, run + "--moving-crossings 0.5", root);
    ck_assert_msg(moving.status == 0 && moving.err.find("--moving-crossings") == std::string::npos, "status %d, stderr: %s",
                  moving.status, moving.err.c_str());
    ck_assert(shares() == (std::vector<double>{0.6, 0.15, 0, 0, 0.5}));
    // And the learning rates, each given alone.
    auto rates = [&] {
      auto j = taptr::Json::parse(taptr_test::slurp(official + "/trainer.json")).at("options");
      return std::vector<double>{j.at("lr").as_number(), j.at("backbone_lr").as_number()};
    };
    const auto rates_before = rates();
    auto slower = taptr_test::run_tool(tool, run + "--lr 3e-5", root);
    ck_assert_msg(slower.status == 0 && slower.err.find("--lr") == std::string::npos, "status %d, stderr: %s",
                  slower.status, slower.err.c_str());
    ck_assert(rates() == (std::vector<double>{3e-5, rates_before[1]}));
    auto backbone = taptr_test::run_tool(tool, run + "--backbone-lr 2e-5", root);
    ck_assert_msg(backbone.status == 0, "status %d, stderr: %s", backbone.status, backbone.err.c_str());
    ck_assert(rates() == (std::vector<double>{3e-5, 2e-5}));
  }

  const std::string log = root + "/old-log.csv";
  std::ofstream(log) << "step,loss,location,visibility,lr,step_seconds,val_aj,val_davg,val_oa,matching\n1,0.5,,,,,,,,0.1\n";
  ck_assert(taptr::extend_training_log_header(log));
  const std::string extended = taptr_test::slurp(log);
  const std::string expected = std::string(taptr::kTrainingLogHeader) + "\n1,0.5,,,,,,,,0.1\n";
  ck_assert_str_eq(extended.c_str(), expected.c_str());
  ck_assert(!taptr::extend_training_log_header(log));
  ck_assert(!taptr::extend_training_log_header(root + "/absent.csv"));
  std::ofstream(log) << "step,loss,location,visibility,lr,step_seconds,val_aj,val_davg,val_oa,matching\r\n1,2\r\n";
  ck_assert(taptr::extend_training_log_header(log));  // CRLF line ends
  const std::string crlf = taptr_test::slurp(log);
  const std::string crlf_expected = std::string(taptr::kTrainingLogHeader) + "\n1,2\r\n";
  ck_assert_str_eq(crlf.c_str(), crlf_expected.c_str());
  std::ofstream(log) << "frame,x,y\n1,2,3\n";
  bool refused = false;
  try {
    taptr::extend_training_log_header(log);
  } catch (const taptr::Error&) {
    refused = true;
  }
  ck_assert_msg(refused, "a log with other columns was rewritten");
}
END_TEST

int main() {
  taptr::prefer_avx512_kernels();  // as the tools and the element do
  taptr::set_cpu_threads(2);
  return taptr_test::run_cases("training", {{"training", 600, true}});
}
