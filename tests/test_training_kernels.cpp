// The training kernels (runtime/training_kernels.h) against LibTorch's
// operators through autograd: the same values and gradients up to float
// rounding, kernel by kernel and for a whole training step of a model.
#include <cmath>
#include <string>

#include "taptr/io/config.h"
#include "taptr/model/cost_volume.h"
#include "taptr/model/feature_levels.h"
#include "taptr/model/kernels/fast_linear.h"
#include "taptr/model/taptr_model.h"
#include "taptr/runtime/cpu_kernels.h"
#include "taptr/runtime/error.h"
#include "taptr/runtime/threads.h"
#include "taptr/runtime/training_kernels.h"
#include "taptr/synthetic/video.h"
#include "taptr/tracking/frame_preprocessing.h"
#include "taptr/training/matching_cross_entropy.h"
#include "taptr/training/model_init.h"
#include "taptr/training/tracking_loss.h"
#include "taptr/training/unrolled_tracker.h"
#include "test_common.h"
#include "test_configs.h"

namespace {

// Sets the kernels for the life of the object, then restores the default.
struct KernelsOn {
  explicit KernelsOn(bool on) { taptr::set_training_kernels(on); }
  ~KernelsOn() { taptr::set_training_kernels(true); }
};

// |got - want| <= tolerance * max(1, max |want|), and want not all zero (a
// comparison of zeros would test nothing).
void expect_close(const torch::Tensor& got, const torch::Tensor& want, double tolerance, const std::string& what) {
  ck_assert_msg(got.defined() && want.defined(), "%s: a gradient is missing", what.c_str());
  ck_assert_msg(got.sizes() == want.sizes(), "%s: shapes differ", what.c_str());
  const double scale = want.abs().max().item<double>();
  ck_assert_msg(scale > 0, "%s: the reference is zero (the test exercises nothing)", what.c_str());
  const double err = (got - want).abs().max().item<double>();
  ck_assert_msg(err <= tolerance * std::max(1.0, scale), "%s differs by %g (scale %g)", what.c_str(), err, scale);
}

}  // namespace

TAPTR_TEST(test_linear_rows_gradients_match_libtorch) {
  // Tall token matrices (a training step's shapes, small), a 3-D input, a
  // layer without bias, with and without the fused ReLU, and an input that
  // needs no gradient.
  torch::manual_seed(3);
  struct Shape {
    std::vector<int64_t> x;
    int64_t out;
    bool bias, relu, x_grad;
  };
  for (const Shape& sh : {Shape{{700, 24}, 40, true, false, true}, Shape{{3, 90, 16}, 64, true, true, true},
                          Shape{{500, 32}, 8, false, true, true}, Shape{{300, 16}, 16, true, false, false}}) {
    const int64_t in = sh.x.back();
    auto x0 = torch::randn(sh.x), w0 = torch::randn({sh.out, in}) * 0.3, b0 = torch::randn({sh.out});
    std::vector<int64_t> y_shape = sh.x;
    y_shape.back() = sh.out;
    auto upstream = torch::randn(y_shape);
    auto run = [&](bool kernels) {
      KernelsOn k(kernels);
      auto x = x0.clone().requires_grad_(sh.x_grad);
      auto w = w0.clone().requires_grad_(true);
      auto b = sh.bias ? b0.clone().requires_grad_(true) : torch::Tensor();
      auto y = sh.relu ? taptr::linear_relu_rows(x, w, b) : taptr::linear_rows(x, w, b);
      // With oneDNN reachable the kernel itself must have run, or the
      // comparison would be of LibTorch with itself.
      if (kernels && taptr::linear_rows_kernel() == "oneDNN sgemm")
        ck_assert_msg(y.grad_fn()->name().find("OneDnnLinear") != std::string::npos, "ran %s",
                      y.grad_fn()->name().c_str());
      (y * upstream).sum().backward();
      return std::vector<torch::Tensor>{y.detach(), sh.x_grad ? x.grad() : torch::Tensor(), w.grad(),
                                        sh.bias ? b.grad() : torch::Tensor()};
    };
    auto want = run(false), got = run(true);
    const std::string name = std::to_string(sh.x.front()) + " rows, relu " + std::to_string(sh.relu);
    expect_close(got[0], want[0], 1e-5, name + ": output");
    if (sh.x_grad) expect_close(got[1], want[1], 1e-5, name + ": input gradient");
    else ck_assert(!got[1].defined());
    expect_close(got[2], want[2], 1e-5, name + ": weight gradient");
    if (sh.bias) expect_close(got[3], want[3], 1e-5, name + ": bias gradient");
  }
}
END_TEST

TAPTR_TEST(test_cost_volume_gradients_match_volumes) {
  // The local correlation with its backward against the full volumes
  // through grid_sample: samples and the gradients of the queries, the maps
  // and the centres. Centres well inside, near the borders (samples clamped,
  // with no centre gradient) and beyond them. Not exactly on integer
  // positions: there bilinear sampling has a kink, and which side's slope
  // either path takes depends on how the coordinate rounds.
  torch::manual_seed(9);
  taptr::ModelConfig c = taptr::ModelConfig::named("tiny-r18");
  taptr::CostVolume cv(c);
  taptr::FeatureLevels levels;
  levels.add(16, 12);
  levels.add(10, 8);
  levels.add(4, 3);
  levels.add(2, 2);
  const int64_t S = 3, N = 48, C = c.hidden_dim;
  std::vector<std::vector<torch::Tensor>> maps0;
  for (int64_t s = 0; s < S; ++s) {
    std::vector<torch::Tensor> frame;
    for (int64_t l = 0; l < levels.count(); ++l) frame.push_back(torch::randn({C, levels.heights[l], levels.widths[l]}));
    maps0.push_back(frame);
  }
  auto queries0 = torch::randn({S, N, C});
  auto reference0 = torch::rand({S, N, 2}) * 1.2 - 0.1;
  // Level-0 pixel positions just inside the first and the last pixel
  // (normalised by size - 1, level 0 is 12 wide and 16 high), and a
  // far-away centre.
  reference0[0][0] = torch::tensor({0.013f / 11, 0.021f / 15});
  reference0[0][1] = torch::tensor({10.987f / 11, 14.991f / 15});
  reference0[0][2] = torch::tensor({2.51f / 11, 14.37f / 15});
  reference0[1][0] = torch::tensor({4.0f, -3.0f});
  reference0[1][1] = torch::tensor({1e20f, -1e20f});
  auto upstream = torch::randn({S, N, 4 * 49});
  using Method = taptr::CostVolumeImpl::Method;
  for (bool swap : {false, true}) {
    auto run = [&](bool kernels) {
      KernelsOn k(kernels);
      std::vector<std::vector<torch::Tensor>> maps;
      for (const auto& frame : maps0) {
        std::vector<torch::Tensor> f;
        for (const auto& m : frame) f.push_back(m.clone().requires_grad_(true));
        maps.push_back(f);
      }
      auto queries = queries0.clone().requires_grad_(true);
      auto reference = reference0.clone().requires_grad_(true);
      auto prepared = cv->prepare(maps, queries);
      ck_assert_int_eq(static_cast<int>(prepared.method), static_cast<int>(kernels ? Method::local : Method::volumes));
      auto samples = cv->sample(prepared, reference, swap);
      (samples * upstream).sum().backward();
      std::vector<torch::Tensor> out = {samples.detach(), queries.grad(), reference.grad()};
      for (const auto& frame : maps)
        for (const auto& m : frame) out.push_back(m.grad());
      return out;
    };
    auto want = run(false), got = run(true);
    const std::string sw = swap ? " (swapped)" : "";
    expect_close(got[0], want[0], 1e-5, "samples" + sw);
    expect_close(got[1], want[1], 1e-5, "query gradient" + sw);
    expect_close(got[2], want[2], 1e-4, "centre gradient" + sw);
    for (size_t i = 3; i < got.size(); ++i) expect_close(got[i], want[i], 1e-5, "map gradient " + std::to_string(i - 3) + sw);
    // The clamped centres beyond the map have no gradient in either.
    ck_assert(torch::equal(got[2][1][0], torch::zeros({2})));
    ck_assert(torch::equal(got[2][1][1], torch::zeros({2})));
  }
  // A non-finite centre is refused before any sampling, as grid_sample's is
  // (the trainer skips such a step).
  KernelsOn k(true);
  auto queries = queries0.clone().requires_grad_(true);
  auto reference = reference0.clone();
  reference[2][5][0] = std::nanf("");
  bool refused = false;
  try {
    cv->sample(cv->prepare(maps0, queries), reference, false);
  } catch (const taptr::NonFiniteError&) {
    refused = true;
  }
  ck_assert_msg(refused, "a NaN centre was not refused");
}
END_TEST

TAPTR_TEST(test_matching_cross_entropy_matches_tensor_ops) {
  // Against log_softmax and a dense target: rows with four corners, with
  // corners off the map (weight zero), with none on it, and with row weight
  // zero; a row length that is not a multiple of eight.
  torch::manual_seed(4);
  const int64_t R = 37, P = 61;
  auto logits0 = torch::randn({R, P}) * 3;
  auto index = torch::randint(0, P, {R, 4}, torch::kLong);
  auto weight = torch::rand({R, 4});
  weight[1][2] = 0;
  weight[2] = torch::zeros({4});
  weight = weight / torch::clamp_min(weight.sum(-1, true), 1e-6);
  auto row_weight = torch::rand({R});
  row_weight[3] = 0;
  auto run = [&](bool fused) {
    auto logits = logits0.clone().requires_grad_(true);
    torch::Tensor loss;
    if (fused) {
      loss = taptr::matching_cross_entropy(logits, index, weight, row_weight);
    } else {
      auto target = torch::zeros({R, P}).scatter_add_(1, index, weight);
      loss = (-(target * torch::log_softmax(logits, -1)).sum(-1) * row_weight).sum();
    }
    (loss * 1.7).backward();
    return std::vector<torch::Tensor>{loss.detach(), logits.grad()};
  };
  auto want = run(false), got = run(true);
  expect_close(got[0], want[0], 1e-5, "loss");
  expect_close(got[1], want[1], 1e-5, "logit gradient");
  ck_assert(torch::equal(got[1][3], torch::zeros({P})));
  auto bad = index.clone();
  bad[5][1] = P;
  bool refused = false;
  try {
    taptr::matching_cross_entropy(logits0, bad, weight, row_weight);
  } catch (const taptr::Error& e) {
    refused = std::string(e.what()).find("outside the row") != std::string::npos;
  }
  ck_assert_msg(refused, "an index past the row was not refused");
}
END_TEST

TAPTR_TEST(test_training_step_gradients_match_reference) {
  // A whole forward and backward pass of a small model of the shipped
  // architecture on a 12-frame clip (two windows, the matching loss): every
  // trained tensor's gradient with the kernels equals LibTorch's.
  torch::manual_seed(21);
  auto c = taptr_test::tiny_training_config();
  taptr::TaptrModel m(c);
  taptr::initialize_for_training(m, 1);
  taptr::SyntheticVideoOptions o;
  o.frames = 12;
  o.height = c.input_height;
  o.width = c.input_width;
  o.points = 24;
  o.first_visible_query_fraction = 0.5;
  auto v = taptr::generate_synthetic_video(o, 5);
  auto norm = torch::tensor({1.0f / (o.width - 1), 1.0f / (o.height - 1)});
  auto frames = taptr::prepare_frames(v.video, o.height, o.width);
  auto queries = torch::cat({v.queries.narrow(1, 0, 1), v.queries.narrow(1, 1, 2) * norm}, 1);
  auto gt = v.tracks * norm;
  auto occluded = v.occluded.to(torch::kBool);
  auto qframes = v.queries.select(1, 0).round().to(torch::kLong);
  auto tensors = taptr::trainable_tensors(m);
  for (auto& t : tensors) t.tensor.requires_grad_(true);
  taptr::TrackingLossWeights weights;
  weights.matching = 1;
  auto run = [&](bool kernels) {
    KernelsOn k(kernels);
    for (auto& t : tensors) t.tensor.mutable_grad() = torch::Tensor();
    auto out = taptr::run_unrolled_windows(m, frames, queries, false, true);
    auto loss = taptr::tracking_loss(out, gt, occluded, qframes, weights).total;
    loss.backward();
    std::vector<torch::Tensor> g = {loss.detach()};
    for (auto& t : tensors) g.push_back(t.tensor.grad().defined() ? t.tensor.grad().clone() : torch::Tensor());
    return g;
  };
  auto want = run(false), got = run(true);
  expect_close(got[0], want[0], 1e-5, "loss");
  int compared = 0;
  for (size_t i = 1; i < want.size(); ++i) {
    const std::string& name = tensors[i - 1].name;
    ck_assert_msg(want[i].defined() == got[i].defined(), "%s: a gradient in one run only", name.c_str());
    if (!want[i].defined() || want[i].abs().max().item<double>() == 0) continue;
    expect_close(got[i], want[i], 2e-4, name);
    ++compared;
  }
  ck_assert_msg(compared > 40, "only %d tensors had gradients", compared);
}
END_TEST

int main() {
  taptr::prefer_avx512_kernels();  // as the tools and the element do
  taptr::set_cpu_threads(2);
  return taptr_test::run_cases("training-kernels", {{"kernels", 300, true}});
}
