// Unit tests of model blocks that the fixtures do not pin down on their
// own: the deformable-attention CPU kernel and its gradients against the
// grid_sample formulation, the inference paths of multi-head attention and
// of linear layers against tensor ops, the window schedule, the logit
// clamp, the sine encodings and their CPU kernel, the threads of the CPU
// kernels, the inference caches (position encodings, folded BatchNorm), and
// non-default architectures.
#include <cmath>

#include "taptr/io/config.h"
#include "taptr/io/model_file.h"
#include "taptr/model/cost_volume.h"
#include "taptr/model/deformable_encoder.h"
#include "taptr/model/kernels/fast_linear.h"
#include "taptr/model/kernels/level_tokens_cpu.h"
#include "taptr/model/kernels/max_pool_cpu.h"
#include "taptr/model/kernels/ms_deform_attn_cpu.h"
#include "taptr/model/kernels/residual_norm_cpu.h"
#include "taptr/model/kernels/sine_encode_cpu.h"
#include "taptr/model/logit.h"
#include "taptr/model/ms_deform_attn.h"
#include "taptr/model/multihead_attention.h"
#include "taptr/model/position_encoding.h"
#include "taptr/model/window_schedule.h"
#include "taptr/runtime/cpu_kernels.h"
#include "taptr/runtime/error.h"
#include "taptr/runtime/threads.h"
#include "taptr/tracking/offline_tracker.h"
#include "test_common.h"
#include "test_configs.h"

using namespace taptr;

TAPTR_TEST(test_msda_kernel_matches_grid_sample) {
  torch::manual_seed(3);
  torch::NoGradGuard no_grad;
  FeatureLevels levels;
  levels.add(13, 11);
  levels.add(7, 6);
  levels.add(4, 3);
  const int64_t C = 48, M = 3, L = 3, P = 5, B = 2, Lq = 257;
  MSDeformAttn attn(C, L, M, P);
  // Large offsets so that many samples fall outside the maps (zero padding).
  attn->sampling_offsets->weight.normal_(0, 1.0);
  attn->sampling_offsets->bias.normal_(0, 4.0);
  // Logits far apart too: the inference kernel takes its own softmax.
  attn->attention_weights->bias.normal_(0, 30.0);
  auto query = torch::randn({B, Lq, C});
  auto reference = torch::rand({B, Lq, 2}) * 1.4 - 0.2;
  // A few references exactly on pixel centres and map borders.
  reference[0][0] = torch::tensor({0.0f, 0.0f});
  reference[0][1] = torch::tensor({1.0f, 1.0f});
  reference[1][2] = torch::tensor({0.5f / 11, 0.5f / 13});
  auto value = attn->project_value(torch::randn({B, levels.tokens, C}));
  attn->set_use_grid_sample(true);
  auto ref_out = attn->forward_batched(query, reference, value, levels);
  attn->set_use_grid_sample(false);
  auto out = attn->forward_batched(query, reference, value, levels);
  const double err = (out - ref_out).abs().max().item<double>();
  const double scale = ref_out.abs().max().item<double>();
  ck_assert_msg(err <= 1e-5 * std::max(1.0, scale), "kernel differs from grid_sample by %g (scale %g)", err, scale);
}
END_TEST

TAPTR_TEST(test_msda_kernel_power_of_two_edges) {
  // Samples at the largest float below the width (height) of an 8x8 map,
  // where the corner index once came out as 8: the forward read the next
  // row or past the values, the backward wrote there. The values sit in a
  // larger buffer whose rest holds 1000, so a read past them shows.
  const int64_t W = 8, D = 4;
  FeatureLevels levels;
  levels.add(W, W);
  auto buffer = torch::full({W * W + 16, D}, 1000.0f);
  buffer.narrow(0, 0, W * W).copy_(torch::rand({W * W, D}));
  const float edge = std::nextafter(static_cast<float>(W), 0.0f);  // 8 - 2^-21
  // x = reference * W - 0.5 + offset = 3.5 + (edge - 3.5), exact in float
  auto reference = torch::full({1, 2, 2}, 0.5f);
  auto offsets = torch::zeros({1, 2, 1, 1, 1, 2});
  offsets[0][0][0][0][0][0] = edge - 3.5f;  // x at the right edge, y = 3.75
  offsets[0][0][0][0][0][1] = 0.25f;
  offsets[0][1][0][0][0][0] = 0.25f;  // x = 3.75, y at the bottom edge
  offsets[0][1][0][0][0][1] = edge - 3.5f;
  auto weights = torch::ones({1, 2, 1, 1, 1});
  // Zero-padded bilinear: only column (row) 7, with weight 1 - frac = 2^-21.
  auto v = buffer.narrow(0, 0, W * W).view({W, W, D});
  const double a = static_cast<double>(edge) - 7.0;
  auto want0 = ((1 - a) * (0.25 * v[3][7] + 0.75 * v[4][7])).to(torch::kFloat32);
  auto want1 = ((1 - a) * (0.25 * v[7][3] + 0.75 * v[7][4])).to(torch::kFloat32);
  {
    torch::NoGradGuard no_grad;
    auto out = ms_deform_attn_sample_cpu({buffer.narrow(0, 0, W * W)}, 1, reference, offsets, weights, levels);
    ck_assert_msg(torch::allclose(out[0][0], want0, 0, 1e-6), "right edge: %g", out[0][0].abs().max().item<double>());
    ck_assert_msg(torch::allclose(out[0][1], want1, 0, 1e-6), "bottom edge: %g", out[0][1].abs().max().item<double>());
  }
  auto values = buffer.narrow(0, 0, W * W).clone().requires_grad_(true);
  auto out = ms_deform_attn_sample_cpu_differentiable({values}, 1, reference, offsets, weights, levels);
  out.sum().backward();
  auto g = values.grad().view({W, W, D});
  // Gradient only on column 7 (rows 3, 4) and row 7 (columns 3, 4).
  auto touched = torch::zeros({W, W}, torch::kBool);
  touched[3][7] = touched[4][7] = touched[7][3] = touched[7][4] = true;
  ck_assert_msg(torch::equal(g.abs().sum(-1) > 0, touched), "value gradient outside the four cells");
}
END_TEST

TAPTR_TEST(test_msda_kernel_gradients_match_grid_sample) {
  // The training path on CPU (the kernel with its own backward) against
  // autograd through grid_sample: gradients of the query, the reference, the
  // value tokens and every parameter, at head width 16 (a specialised loop)
  // and 12 (the generic one), with many samples off the maps and on borders.
  for (int64_t C : {48, 36}) {
    torch::manual_seed(11);
    FeatureLevels levels;
    levels.add(13, 11);
    levels.add(7, 6);
    levels.add(4, 3);
    const int64_t M = 3, L = 3, P = 5, B = 2, Lq = 131;
    MSDeformAttn attn(C, L, M, P);
    {
      torch::NoGradGuard no_grad;
      attn->sampling_offsets->weight.normal_(0, 1.0);
      attn->sampling_offsets->bias.normal_(0, 4.0);
    }
    auto query = torch::randn({B, Lq, C}, torch::requires_grad());
    auto reference0 = torch::rand({B, Lq, 2}) * 1.4 - 0.2;
    reference0[0][0] = torch::tensor({0.0f, 0.0f});
    reference0[0][1] = torch::tensor({1.0f, 1.0f});
    reference0[1][2] = torch::tensor({0.5f / 11, 0.5f / 13});
    auto reference = reference0.clone().requires_grad_(true);
    auto tokens = torch::randn({B, levels.tokens, C}, torch::requires_grad());
    auto upstream = torch::randn({B, Lq, C});
    auto params = attn->parameters();
    auto grads = [&](bool grid_sample) {
      attn->set_use_grid_sample(grid_sample);
      attn->zero_grad();
      for (auto* t : {&query, &reference, &tokens}) t->mutable_grad() = torch::Tensor();
      auto out = attn->forward_batched(query, reference, attn->project_value(tokens), levels);
      (out * upstream).sum().backward();
      std::vector<torch::Tensor> g = {query.grad().clone(), reference.grad().clone(), tokens.grad().clone()};
      for (auto& p : params) g.push_back(p.grad().clone());
      return g;
    };
    auto want = grads(true), got = grads(false);
    const char* names[] = {"query", "reference", "value tokens"};
    for (size_t i = 0; i < want.size(); ++i) {
      const double err = (got[i] - want[i]).abs().max().item<double>();
      const double scale = want[i].abs().max().item<double>();
      ck_assert_msg(scale > 0, "C=%lld: gradient %zu is zero (the test exercises nothing)", (long long)C, i);
      ck_assert_msg(err <= 2e-5 * std::max(1.0, scale), "C=%lld: gradient of %s differs by %g (scale %g)",
                    (long long)C, i < 3 ? names[i] : "a parameter", err, scale);
    }
  }
}
END_TEST

TAPTR_TEST(test_attention_inference_paths_match_tensor_ops) {
  // The inference paths of multi-head attention (the short-sequence kernel
  // of the temporal attention; for the spatial one the long-sequence kernel
  // at head widths 16 and 24, and the frame-by-frame products at width 12)
  // against the same attention computed with autograd on (tensor ops), with
  // and without a mask. Lengths 40 and 70 are not multiples of the kernel's
  // 64-key blocks.
  torch::manual_seed(5);
  const int64_t B = 7, H = 4;
  for (int64_t E : {48, 64, 96})
  for (int64_t L : {8, 40, 70}) {
    MultiheadAttention attn(E, H);
    auto x = torch::randn({L, B, E});
    auto q = torch::randn({L, B, E});
    auto forbidden = torch::rand({B, L, L}) < 0.3;
    forbidden.logical_and_(torch::eye(L, torch::kBool).logical_not());  // every row keeps itself
    for (bool with_mask : {false, true}) {
      torch::Tensor mask = with_mask ? forbidden : torch::Tensor();
      auto reference = attn(q, q, x, mask).detach();
      torch::Tensor fast;
      {
        torch::NoGradGuard no_grad;
        fast = attn(q, q, x, mask);
      }
      const double err = (fast - reference).abs().max().item<double>();
      ck_assert_msg(err <= 1e-5, "inference attention differs by %g (width %d, length %d, mask %d)", err,
                    static_cast<int>(E), static_cast<int>(L), with_mask);
    }
    // The mask matters: attending everywhere gives another result.
    torch::NoGradGuard no_grad;
    const double change = (attn(q, q, x, forbidden) - attn(q, q, x)).abs().max().item<double>();
    ck_assert_msg(change > 1e-3, "the mask changed nothing (%g, length %d)", change, static_cast<int>(L));
  }
}
END_TEST

TAPTR_TEST(test_cost_volume_methods_agree) {
  // The volume path (dot products, then sampling), the feature path
  // (sampling, then dot products) and the local kernel (dot products only
  // where the samples need them) give the same correlation samples.
  torch::manual_seed(5);
  torch::NoGradGuard no_grad;
  ModelConfig c = ModelConfig::named("tiny-r18");
  CostVolume cv(c);
  FeatureLevels levels;
  levels.add(16, 12);
  levels.add(10, 8);  // an 8-wide level: the local kernel's 8x8 block spans it
  levels.add(4, 3);
  levels.add(2, 2);
  const int64_t S = 3, N = 40;  // centres well inside the maps (no clamping) and at their borders
  std::vector<std::vector<torch::Tensor>> maps;
  for (int64_t s = 0; s < S; ++s) maps.push_back(cv->map_memory(torch::randn({levels.tokens, c.hidden_dim}), levels));
  auto queries = torch::randn({S, N, c.hidden_dim});
  auto reference = torch::rand({S, N, 2}) * 1.2 - 0.1;  // some centres outside: border padding
  using Method = CostVolumeImpl::Method;
  ck_assert(cv->prepare(maps, queries).method == Method::local);
  for (bool swap : {false, true}) {
    auto a = cv->sample(cv->prepare(maps, queries, Method::volumes), reference, swap);
    ck_assert_int_eq(a.size(2), 4 * 49);
    const double tolerance = 1e-5 * std::max(1.0, a.abs().max().item<double>());
    for (Method m : {Method::features, Method::local}) {
      auto b = cv->sample(cv->prepare(maps, queries, m), reference, swap);
      const double err = (a - b).abs().max().item<double>();
      ck_assert_msg(err <= tolerance, "volume and %s paths differ by %g", m == Method::local ? "local" : "feature", err);
    }
  }
}
END_TEST

TAPTR_TEST(test_residual_layer_norm_matches_tensor_ops) {
  torch::manual_seed(11);
  for (int64_t C : {64, 24, 20}) {  // 20: not a multiple of 8, the tensor-op path
    torch::nn::LayerNorm norm(torch::nn::LayerNormOptions({C}));
    {
      torch::NoGradGuard no_grad;
      norm->weight.normal_(1, 0.5);
      norm->bias.normal_(0, 0.5);
    }
    auto check = [&](const torch::Tensor& x, const torch::Tensor& y, const char* what) {
      torch::NoGradGuard no_grad;
      // Against double: at the offset of 100 below, float rounding of x + y
      // alone puts LibTorch's own float layer norm 2-3e-5 off; a one-pass
      // variance (E[v²] - mean²) was 3e-3 off.
      auto expected = torch::layer_norm((x + y).to(torch::kFloat64), {C}, norm->weight.to(torch::kFloat64),
                                        norm->bias.to(torch::kFloat64), norm->options.eps())
                          .to(torch::kFloat32);
      auto libtorch = torch::layer_norm(x + y, {C}, norm->weight, norm->bias, norm->options.eps());
      auto got = residual_layer_norm(x, y, norm);
      const double err = (got - expected).abs().max().item<double>();
      const double err_libtorch = (libtorch - expected).abs().max().item<double>();
      std::printf("residual_layer_norm C=%lld %s: %.3g from double (LibTorch's float: %.3g)\n", (long long)C, what, err,
                  err_libtorch);
      ck_assert_msg(err < 6e-5, "C=%lld %s: differs by %g", (long long)C, what, err);
      auto out = torch::full(x.sizes(), 7.0f);
      auto into = residual_layer_norm(x, y, norm, out);
      ck_assert(into.data_ptr() == out.data_ptr());
      ck_assert_msg((out - expected).abs().max().item<double>() < 6e-5, "C=%lld %s: into out", (long long)C, what);
    };
    // Rows with a large common offset (cancellation in a one-pass variance).
    auto x = torch::randn({8, 37, C}) + 100;
    auto y = torch::randn({8, 37, C});
    check(x, y, "contiguous");
    check(x, torch::randn({37, 8, C}).transpose(0, 1), "transposed y");
    check(x.reshape({-1, C}).narrow(0, 5, 100), y.reshape({-1, C}).narrow(0, 9, 100), "row blocks");
    // Training: the tensor-op path, with gradients to the weights.
    auto xg = torch::randn({4, C}, torch::requires_grad());
    residual_layer_norm(xg, torch::randn({4, C}), norm).pow(2).sum().backward();
    ck_assert(xg.grad().defined() && norm->weight.grad().defined());
    norm->weight.mutable_grad() = torch::Tensor();
  }
}
END_TEST

TAPTR_TEST(test_level_tokens_match_flatten_and_cat) {
  torch::manual_seed(12);
  // Level sizes with tails of the 8x8 tiles (7x7, 3x5) and a channel count
  // that is not a multiple of 8.
  for (int64_t C : {64, 20}) {
    std::vector<torch::Tensor> maps;
    for (auto hw : std::vector<std::pair<int64_t, int64_t>>{{28, 28}, {14, 14}, {7, 7}, {3, 5}})
      maps.push_back(torch::randn({2, C, hw.first, hw.second}));
    std::vector<torch::Tensor> views;
    for (const auto& m : maps) views.push_back(m.flatten(2).transpose(1, 2));
    auto expected = torch::cat(views, 1);
    torch::NoGradGuard no_grad;
    auto got = level_tokens(maps);
    ck_assert(got.is_contiguous());
    ck_assert(got.sizes() == expected.sizes());
    ck_assert_msg(torch::equal(got, expected), "C=%lld: tokens differ", (long long)C);
  }
}
END_TEST

TAPTR_TEST(test_window_schedule) {
  auto w24 = window_schedule(24, 8, 4);
  ck_assert_int_eq(w24.size(), 5);
  for (int64_t i = 0; i < 5; ++i) {
    ck_assert_int_eq(w24[i].head, 4 * i);
    ck_assert_int_eq(w24[i].tail, 4 * i + 7);
  }
  auto w25 = window_schedule(25, 8, 4);
  ck_assert_int_eq(w25.size(), 6);
  ck_assert_int_eq(w25.back().head, 17);
  ck_assert_int_eq(w25.back().tail, 24);
  auto w13 = window_schedule(13, 8, 4);
  ck_assert_int_eq(w13.size(), 3);
  ck_assert_int_eq(w13[2].head, 5);
  ck_assert_int_eq(window_schedule(8, 8, 4).size(), 1);
  ck_assert_int_eq(content_padding_gap(24), 1);
  ck_assert_int_eq(content_padding_gap(47), 1);
  ck_assert_int_eq(content_padding_gap(48), 2);
  ck_assert_int_eq(content_padding_gap(50), 2);
  ck_assert_int_eq(content_padding_gap(240), 10);
  bool threw = false;
  try {
    window_schedule(7, 8, 4);
  } catch (const taptr::Error&) {
    threw = true;
  }
  ck_assert(threw);
}
END_TEST

TAPTR_TEST(test_inverse_sigmoid_clamp) {
  auto x = torch::tensor({-0.5f, 0.0f, 0.5f, 1.0f, 2.0f});
  auto y = inverse_sigmoid(x);
  ck_assert(std::fabs(y[0].item<double>() - std::log(1e-3)) < 1e-5);  // clamp(0) -> log(1e-3 / 1)
  ck_assert(std::fabs(y[1].item<double>() - std::log(1e-3)) < 1e-5);
  ck_assert(std::fabs(y[2].item<double>()) < 1e-7);
  ck_assert(std::fabs(y[3].item<double>() + std::log(1e-3)) < 1e-5);
  ck_assert(std::fabs(y[4].item<double>() + std::log(1e-3)) < 1e-5);
}
END_TEST

TAPTR_TEST(test_sine_encodings) {
  for (int n : {8, 7}) {  // an odd count ends with a sin channel
    auto e = sine_encode(torch::tensor({1.3f}), n, 10.0);
    ck_assert_int_eq(e.size(-1), n);
    for (int k = 0; k < n; ++k) {
      const double f = std::pow(10.0, 2.0 * (k / 2) / n);
      const double want = (k % 2 == 0) ? std::sin(1.3 / f) : std::cos(1.3 / f);
      ck_assert_msg(std::fabs(e[0][k].item<double>() - want) < 1e-6, "%d channels: channel %d", n, k);
    }
  }
  // Feature map: channels [y, x], positions (i+1)/(size+eps)*2pi.
  auto m = sine_position_map(8, 3, 5, 10.0, 10.0, torch::TensorOptions());
  ck_assert_int_eq(m.size(0), 8);
  const double y1 = 2.0 / (3 + 1e-6) * 2 * M_PI, x3 = 4.0 / (5 + 1e-6) * 2 * M_PI;
  ck_assert(std::fabs(m[0][1][4].item<double>() - std::sin(y1)) < 1e-5);
  ck_assert(std::fabs(m[4][1][3].item<double>() - std::sin(x3)) < 1e-5);
  // Box embedding: 4 x 128 channels in the order y, x, w, h.
  auto b = sine_box_embedding(torch::tensor({{0.1f, 0.7f, 0.5f, 0.5f}}), 10.0);
  ck_assert_int_eq(b.size(1), 512);
  ck_assert(std::fabs(b[0][0].item<double>() - std::sin(0.7 * 2 * M_PI)) < 1e-5);
  ck_assert(std::fabs(b[0][128].item<double>() - std::sin(0.1 * 2 * M_PI)) < 1e-5);
}
END_TEST

TAPTR_TEST(test_sine_kernel_matches_sin) {
  // The inference kernel's sine against double-precision sin, over the
  // encodings' range and beyond; then whole encodings against the tensor
  // ops that training uses.
  double worst = 0;
  float worst_x = 0;
  for (float x = -300.f; x <= 300.f; x += 0.000731f) {
    const double err = std::fabs(static_cast<double>(sine_for_encoding(x)) - std::sin(static_cast<double>(x)));
    if (err > worst) worst = err, worst_x = x;
  }
  ck_assert_msg(worst < 2.5e-7, "sine off by %g at %g", worst, worst_x);
  ck_assert(sine_for_encoding(0.f) == 0.f);
  torch::NoGradGuard no_grad;
  auto boxes = torch::rand({8, 33, 4});
  auto got = sine_box_embedding(boxes, 10000.0);
  torch::Tensor want;
  {
    torch::AutoGradMode grad(true);  // the tensor-op path
    auto b = boxes.clone().requires_grad_(true);
    want = sine_box_embedding(b, 10000.0).detach();
  }
  ck_assert(got.sizes() == want.sizes());
  ck_assert_msg(torch::allclose(got, want, 0, 3e-7), "box embedding off by %g", (got - want).abs().max().item<double>());
  auto values = torch::randn({5, 7}) * 40;  // negative and large arguments
  auto kernel = sine_encode(values, 9, 10.0);
  torch::AutoGradMode grad(true);
  auto reference = sine_encode(values.clone().requires_grad_(true), 9, 10.0).detach();
  ck_assert_msg(torch::allclose(kernel, reference, 0, 3e-7), "encoding off by %g",
                (kernel - reference).abs().max().item<double>());
}
END_TEST

TAPTR_TEST(test_kernels_use_the_threads) {
  // libtaptr compiled without OpenMP would run its kernels on one thread.
  ck_assert_int_eq(kernel_threads(), 2);
  taptr::set_cpu_threads(1);
  ck_assert_int_eq(kernel_threads(), 1);
  taptr::set_cpu_threads(2);
}
END_TEST

TAPTR_TEST(test_other_architectures_run) {
  // A configuration far from the defaults: every size parameter changed.
  ModelConfig c = taptr_test::far_config();
  TaptrModel model = random_model(c, 7);
  auto video = (torch::rand({11, 64, 96, 3}) * 255).to(torch::kUInt8);
  auto queries = torch::tensor({{0.f, 10.f, 20.f}, {4.f, 95.f, 0.f}, {10.f, 50.f, 30.f}});
  ClipTracks out = track_clip(model, video, queries);
  ck_assert_int_eq(out.tracks.size(0), 3);
  ck_assert_int_eq(out.tracks.size(1), 11);
  ck_assert(torch::isfinite(out.tracks).all().item<bool>());
  ck_assert(torch::isfinite(out.visibility).all().item<bool>());
  ck_assert_int_eq(out.raw.windows.size(), 3);  // [0-5], [3-8], [5-10]
  // At its query frame a point stays where it was asked for (up to the clamp).
  auto err = (out.tracks[0][0] - queries[0].narrow(0, 1, 2)).abs().max().item<double>();
  ck_assert_msg(err < 1e-3, "query frame moved by %g px", err);
  // A model file of this config round-trips.
  const std::string path = taptr_test::scratch_dir("blocks") + "/model.safetensors";
  save_model_file(path, model);
  TaptrModel again = load_model_file(path);
  ClipTracks out2 = track_clip(again, video, queries);
  ck_assert(torch::equal(out.tracks, out2.tracks));
}
END_TEST

TAPTR_TEST(test_inference_caches_follow_weights) {
  // Inference reuses the encoder's position encodings and the backbone's
  // BatchNorm-folded convolutions; a new input size or changed weights
  // (level_embed, a convolution, BatchNorm buffers) must give what a fresh
  // model gives.
  ModelConfig c;
  c.backbone_base_width = 8;
  c.hidden_dim = 32;
  c.dim_feedforward = 32;
  c.enc_layers = 1;
  c.dec_layers = 1;
  c.nheads = 2;
  torch::NoGradGuard no_grad;
  auto change = [](TaptrModel& m, int stage) {  // the stage-th weight change
    if (stage == 1) m->transformer->level_embed.add_(0.5);
    if (stage == 2) m->named_parameters(true)["backbone.0.body.layer1.0.conv1.weight"].mul_(1.5);
    if (stage == 3) m->named_buffers(true)["backbone.0.body.layer2.0.bn2.running_var"].mul_(2);
  };
  TaptrModel reused = random_model(c, 3);
  auto frames_a = torch::rand({1, 3, 64, 96});
  auto frames_b = torch::rand({1, 3, 96, 64});
  auto fresh_memory = [&](const torch::Tensor& frames, int stages) {
    TaptrModel fresh = random_model(c, 3);
    for (int s = 1; s <= stages; ++s) change(fresh, s);
    return fresh->encode_frames(frames);
  };
  auto same = [](const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<double>() < 1e-5; };
  ck_assert(same(reused->encode_frames(frames_a), fresh_memory(frames_a, 0)));
  ck_assert_msg(same(reused->encode_frames(frames_b), fresh_memory(frames_b, 0)), "new input size");
  const char* what[] = {"", "new level_embed", "new convolution weight", "new BatchNorm buffer"};
  for (int stage = 1; stage <= 3; ++stage) {
    change(reused, stage);
    ck_assert_msg(same(reused->encode_frames(frames_b), fresh_memory(frames_b, stage)), "%s", what[stage]);
  }
  ck_assert(same(reused->encode_frames(frames_a), fresh_memory(frames_a, 3)));
}
END_TEST

TAPTR_TEST(test_linear_rows_matches_linear) {
  // The inference product (oneDNN's sgemm where reachable) against
  // torch::linear: few and many rows, 3-d and transposed inputs, no bias.
  torch::NoGradGuard no_grad;
  std::printf("linear_rows: %s\n", linear_rows_kernel().c_str());
  for (int64_t rows : {1, 7, 300, 3060}) {
    for (bool with_bias : {true, false}) {
      auto w = torch::randn({48, 40});
      auto b = with_bias ? torch::randn({48}) : torch::Tensor();
      auto x = torch::randn({rows, 40});
      auto want = torch::nn::functional::linear(x, w, b);
      ck_assert_msg(torch::allclose(linear_rows(x, w, b), want, 1e-4, 1e-4), "%lld rows, bias %d", (long long)rows,
                    with_bias);
      ck_assert_msg(torch::allclose(linear_relu_rows(x, w, b), torch::relu(want), 1e-4, 1e-4),
                    "ReLU, %lld rows, bias %d", (long long)rows, with_bias);
    }
  }
  auto w = torch::randn({24, 16}), b = torch::randn({24});
  auto x = torch::randn({5, 16, 9}).transpose(1, 2);  // [5, 9, 16], not contiguous
  auto y = linear_rows(x, w, b);
  ck_assert_int_eq(y.dim(), 3);
  ck_assert_int_eq(y.size(1), 9);
  ck_assert(torch::allclose(y, torch::nn::functional::linear(x, w, b), 1e-4, 1e-4));
}
END_TEST

TAPTR_TEST(test_stem_max_pool_matches_max_pool2d) {
  // Exact equality with torch::max_pool2d(x, 3, 2, 1): odd and even sizes
  // (the last window half outside), planes of one row or column, a
  // non-contiguous input, and NaN / -inf / +inf values, which max_pool2d
  // propagates (NaN) or keeps.
  torch::NoGradGuard no_grad;
  const std::vector<std::vector<int64_t>> shapes = {{1, 1, 1, 1}, {1, 2, 1, 7}, {1, 3, 6, 1}, {2, 3, 5, 8},
                                                    {1, 32, 80, 80}, {1, 32, 128, 128}, {1, 4, 33, 47}};
  for (const auto& shape : shapes) {
    auto x = torch::randn(shape);
    auto want = torch::max_pool2d(x, 3, 2, 1);
    auto got = max_pool_3x3_s2_cpu(x);
    ck_assert_msg(got.sizes() == want.sizes(), "shape of %lldx%lld", (long long)shape[2], (long long)shape[3]);
    ck_assert_msg(torch::equal(got, want), "values of %lldx%lld", (long long)shape[2], (long long)shape[3]);
  }
  auto x = torch::randn({2, 3, 9, 10});
  auto flat = x.view({-1});
  flat[5] = std::nanf("");
  flat[77] = -INFINITY;
  flat[200] = INFINITY;
  flat.slice(0, 300, 390).fill_(-INFINITY);  // a whole window of -inf
  auto want = torch::max_pool2d(x, 3, 2, 1);
  auto got = max_pool_3x3_s2_cpu(x);
  ck_assert(torch::equal(torch::isnan(got), torch::isnan(want)));
  ck_assert(torch::isnan(got).any().item<bool>());
  ck_assert(torch::equal(torch::nan_to_num(got, 0.0, 1e30, -1e30), torch::nan_to_num(want, 0.0, 1e30, -1e30)));
  auto strided = torch::randn({1, 20, 3, 12}).permute({0, 3, 2, 1});  // [1, 12, 3, 20]
  ck_assert(torch::equal(max_pool_3x3_s2_cpu(strided), torch::max_pool2d(strided, 3, 2, 1)));
}
END_TEST

int main() {
  taptr::prefer_avx512_kernels();  // as the tools and the element do
  taptr::set_cpu_threads(2);
  return taptr_test::run_cases("model-blocks", {{"blocks", 300, true}});
}
