#include "taptr/training/trainer.h"

#include <ATen/CPUGeneratorImpl.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <map>
#include <set>
#include <type_traits>
#include <sstream>

#include <sys/stat.h>

#include "taptr/evaluation/tapvid_metrics.h"
#include "taptr/io/atomic_file.h"
#include "taptr/io/model_file.h"
#include "taptr/io/safetensors.h"
#include "taptr/runtime/error.h"
#include "taptr/tracking/frame_preprocessing.h"
#include "taptr/tracking/online_tracker.h"
#include "taptr/training/decoder_growth.h"
#include "taptr/training/model_init.h"
#include "taptr/training/tracking_loss.h"
#include "taptr/training/unrolled_tracker.h"

namespace taptr {

namespace {

bool file_exists(const std::string& p) {
  struct stat st;
  return ::stat(p.c_str(), &st) == 0;
}

void make_directory(const std::string& dir) {
  if (file_exists(dir)) return;
  if (::mkdir(dir.c_str(), 0755) != 0) throw Error("cannot create the checkpoint directory " + dir);
}

// Seeds of the random streams of one step: independent of how the run got
// to that step (straight or resumed).
uint64_t stream_seed(uint64_t seed, int64_t step, int64_t clip, uint64_t stream) {
  uint64_t h = seed * 0x9E3779B97F4A7C15ull + static_cast<uint64_t>(step) * 0xBF58476D1CE4E5B9ull +
               static_cast<uint64_t>(clip) * 0x94D049BB133111EBull + stream;
  h ^= h >> 31;
  h *= 0xD6E8FEB86659FD93ull;
  h ^= h >> 32;
  return h & 0x7FFFFFFFFFFFull;
}

constexpr uint64_t kValidationSeed = 900000;
constexpr uint64_t kLongValidationSeed = 910000;

// Fixed clips of 256x256 with 64 points, the same for every run and step.
std::vector<SyntheticVideo> make_validation_set(int64_t clips, int64_t frames, uint64_t seed, const TextureBank* textures) {
  std::vector<SyntheticVideo> set;
  for (int64_t i = 0; i < clips; ++i) {
    SyntheticVideoOptions vo;
    vo.frames = frames;
    vo.height = vo.width = 256;
    vo.points = 64;
    vo.textures = textures;
    set.push_back(generate_synthetic_video(vo, seed + static_cast<uint64_t>(i)));
  }
  return set;
}

void check_clip_length(const ModelConfig& config, int64_t frames, int64_t alternate_frames) {
  for (int64_t t : {frames, alternate_frames})
    if (t != 0 && t < config.sliding_window_size)
      throw Error("training clips need at least " + std::to_string(config.sliding_window_size) + " frames, not " +
                  std::to_string(t));
  if (frames == 0) throw Error("training clips need at least " + std::to_string(config.sliding_window_size) + " frames");
}

void check_long_validation(const ModelConfig& config, int64_t clips, int64_t frames) {
  if (clips < 0 || clips > 1000) throw Error("long validation clips: 0 to 1000, not " + std::to_string(clips));
  if (frames < config.sliding_window_size || frames > 10000)
    throw Error("long validation clips need " + std::to_string(config.sliding_window_size) + " to 10000 frames, not " +
                std::to_string(frames));
}

// Parameters and buffers, in module order, each tensor once (the aliased
// heads appear under two names).
std::vector<torch::Tensor> state_tensors(TaptrModel& m) {
  std::vector<torch::Tensor> out;
  std::set<const void*> seen;
  auto add = [&](const torch::Tensor& t) {
    if (seen.insert(t.unsafeGetTensorImpl()).second) out.push_back(t);
  };
  for (auto& p : m->named_parameters(true)) add(p.value());
  for (auto& b : m->named_buffers(true)) add(b.value());
  return out;
}

std::string read_text(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw Error("cannot read " + path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

}  // namespace

Json TrainOptions::to_json() const {
  Json j = Json::object();
  j["config"] = config.to_json();
  j["init_weights"] = init_weights;
  j["steps"] = steps;
  j["accumulate"] = accumulate;
  j["lr"] = lr;
  j["backbone_lr"] = backbone_lr;
  j["weight_decay"] = weight_decay;
  j["clip_norm"] = clip_norm;
  j["ema_decay"] = ema_decay;
  Json drops = Json::array();
  for (auto s : lr_drop_steps) drops.push_back(s);
  j["lr_drop_steps"] = drops;
  j["warmup_steps"] = warmup_steps;
  j["frames"] = frames;
  j["alternate_frames"] = alternate_frames;
  j["points"] = points;
  j["motion_scale"] = motion_scale;
  j["matching_loss"] = matching_loss;
  j["seed"] = static_cast<int64_t>(seed);
  j["validate_every"] = validate_every;
  j["val_clips"] = val_clips;
  j["val_long_clips"] = val_long_clips;
  j["val_long_frames"] = val_long_frames;
  j["checkpoint_every"] = checkpoint_every;
  j["texture_bank"] = texture_bank;
  j["texture_fraction"] = texture_fraction;
  j["real_effects"] = real_effects;
  j["first_visible_queries"] = first_visible_queries;
  j["crossing_clips"] = crossing_clips;
  j["still_camera_clips"] = still_camera_clips;
  j["ground_crossings"] = ground_crossings;
  j["moving_crossings"] = moving_crossings;
  j["augmentation"] = augmentation.to_json();
  return j;
}

TrainOptions TrainOptions::from_json(const Json& j) {
  TrainOptions o;
  o.config = ModelConfig::from_json(j.at("config"), "trainer.json");
  if (j.contains("init_weights")) o.init_weights = j.at("init_weights").as_string();
  o.steps = j.at("steps").as_int();
  o.accumulate = j.at("accumulate").as_int();
  o.lr = j.at("lr").as_number();
  o.backbone_lr = j.at("backbone_lr").as_number();
  o.weight_decay = j.at("weight_decay").as_number();
  o.clip_norm = j.at("clip_norm").as_number();
  o.ema_decay = j.at("ema_decay").as_number();
  for (const auto& s : j.at("lr_drop_steps").as_array()) o.lr_drop_steps.push_back(s.as_int());
  if (j.contains("warmup_steps")) o.warmup_steps = j.at("warmup_steps").as_int();
  o.frames = j.at("frames").as_int();
  if (j.contains("alternate_frames")) o.alternate_frames = j.at("alternate_frames").as_int();
  o.points = j.at("points").as_int();
  if (j.contains("motion_scale")) o.motion_scale = j.at("motion_scale").as_number();
  if (j.contains("matching_loss")) o.matching_loss = j.at("matching_loss").as_number();
  o.seed = static_cast<uint64_t>(j.at("seed").as_int());
  o.validate_every = j.at("validate_every").as_int();
  o.val_clips = j.at("val_clips").as_int();
  if (j.contains("val_long_clips")) o.val_long_clips = j.at("val_long_clips").as_int();
  if (j.contains("val_long_frames")) o.val_long_frames = j.at("val_long_frames").as_int();
  o.checkpoint_every = j.at("checkpoint_every").as_int();
  o.texture_bank = j.at("texture_bank").as_string();
  if (j.contains("texture_fraction")) o.texture_fraction = j.at("texture_fraction").as_number();
  if (j.contains("real_effects")) o.real_effects = j.at("real_effects").as_bool();
  if (j.contains("first_visible_queries")) o.first_visible_queries = j.at("first_visible_queries").as_number();
  if (j.contains("crossing_clips")) o.crossing_clips = j.at("crossing_clips").as_number();
  if (j.contains("still_camera_clips")) o.still_camera_clips = j.at("still_camera_clips").as_number();
  if (j.contains("ground_crossings")) o.ground_crossings = j.at("ground_crossings").as_number();
  if (j.contains("moving_crossings")) o.moving_crossings = j.at("moving_crossings").as_number();
  if (j.contains("augmentation")) o.augmentation = AugmentationOptions::from_json(j.at("augmentation"));
  else o.augmentation = AugmentationOptions::from_json(Json::object());
  return o;
}

namespace {

// The options as every rank must give them: the texture bank may sit at
// another path on each host.
std::string comparable_options(const TrainOptions& o) {
  Json j = o.to_json();
  j["texture_bank"] = "";
  return j.dump();
}

void flatten_json(const Json& j, const std::string& prefix, std::map<std::string, std::string>& out) {
  if (j.is_object()) {
    for (const auto& kv : j.as_object()) flatten_json(kv.second, prefix.empty() ? kv.first : prefix + "." + kv.first, out);
  } else {
    out[prefix] = j.dump();
  }
}

// The first option that differs, for the message of a mismatch.
std::string describe_option_difference(const std::string& root_text, const std::string& own_text) {
  std::map<std::string, std::string> a, b;
  try {
    flatten_json(Json::parse(root_text), "", a);
    flatten_json(Json::parse(own_text), "", b);
  } catch (const std::exception&) {
    return "";
  }
  for (const auto& kv : a) {
    auto it = b.find(kv.first);
    const std::string other = it == b.end() ? "(absent)" : it->second;
    if (other != kv.second) return kv.first + " is " + other + " there, " + kv.second + " on rank 0";
  }
  for (const auto& kv : b)
    if (!a.count(kv.first)) return kv.first + " is " + kv.second + " there, absent on rank 0";
  return "";
}

template <typename Key>
Key optimizer_state_key(const torch::Tensor& p);
template <>
[[maybe_unused]] std::string optimizer_state_key<std::string>(const torch::Tensor& p) {
  return c10::guts::to_string(p.unsafeGetTensorImpl());
}
template <>
[[maybe_unused]] void* optimizer_state_key<void*>(const torch::Tensor& p) {
  return p.unsafeGetTensorImpl();
}

}  // namespace

Trainer::Trainer(const TrainOptions& options, const std::string& directory, torch::Device device,
                 std::shared_ptr<DataParallelGroup> group)
    : options_(options), dir_(directory), device_(device), group_(std::move(group)) {
  if (group_) group_->require_same("training options", comparable_options(options), describe_option_difference);
  if (group_ && !group_->is_root()) receive_from_root();
  else load_from_directory(options);
  if (group_) {
    if (group_->is_root()) share_with_followers();
    std::vector<torch::Tensor> state = state_tensors(model_);
    for (auto& t : state_tensors(ema_)) state.push_back(t);
    group_->broadcast(state);
    check_ranks_identical();
  }
  if (!options_.texture_bank.empty()) textures_ = std::make_unique<TextureBank>(load_texture_bank(options_.texture_bank));
  if (!resumed_) check_long_validation(options_.config, options_.val_long_clips, options_.val_long_frames);
  // Only rank 0 validates.
  if (!group_ || group_->is_root()) {
    validation_ = make_validation_set(options_.val_clips, 24, kValidationSeed, textures_.get());
    validation_long_ = make_validation_set(options_.val_long_clips, options_.val_long_frames, kLongValidationSeed,
                                           textures_.get());
  }
}

void Trainer::load_from_directory(const TrainOptions& options) {
  const std::string state_path = dir_ + "/trainer.json";
  if (file_exists(state_path)) {
    Json state = Json::parse(read_text(state_path));
    options_ = TrainOptions::from_json(state.at("options"));
    options_.steps = options.steps;
    // The same texture bank may live elsewhere on another machine.
    if (!options.texture_bank.empty()) options_.texture_bank = options.texture_bank;
    step_ = state.at("step").as_int();
    if (state.contains("world_size")) checkpoint_world_size_ = state.at("world_size").as_int();
    // The files of a checkpoint are replaced one by one (trainer.json last):
    // an interruption in between leaves weights of a later step.
    for (const char* name : {"model.safetensors", "ema.safetensors"}) {
      const auto meta = read_safetensors(dir_ + "/" + name).metadata;
      const auto it = meta.find("taptr.training_step");
      if (it != meta.end() && it->second != std::to_string(step_))
        throw Error(dir_ + ": incomplete checkpoint: " + name + " is from step " + it->second +
                    " but trainer.json from step " + std::to_string(step_) + " (interrupted while saving?)");
    }
    model_ = load_model_file(dir_ + "/model.safetensors");
    ema_ = load_model_file(dir_ + "/ema.safetensors");
    resumed_ = true;
  } else {
    options_.config.validate("training config");
    check_clip_length(options_.config, options_.frames, options_.alternate_frames);
    if (options_.points < 1 || options_.accumulate < 1 || options_.steps < 0)
      throw Error("points and accumulate must be >= 1, steps >= 0");
    set_matching_loss(options_.matching_loss);
    set_augmentation_probabilities(options_.augmentation.paste_probability, options_.augmentation.blur_probability,
                                   options_.augmentation.panning_probability);
    set_clip_shares(options_.first_visible_queries, options_.crossing_clips, options_.ground_crossings,
                    options_.still_camera_clips, options_.moving_crossings);
    model_ = TaptrModel(options_.config);
    if (options_.init_weights.empty()) {
      initialize_for_training(model_, options_.seed);
    } else {
      auto trained = load_model_file(options_.init_weights);
      copy_into_deeper_decoder(trained, model_);
    }
    make_directory(dir_);  // the log is written from the first step on
    ema_ = TaptrModel(options_.config);
    torch::NoGradGuard no_grad;
    auto src = state_tensors(model_), dst = state_tensors(ema_);
    for (size_t i = 0; i < src.size(); ++i) dst[i].copy_(src[i]);
  }
  model_->to(device_);
  ema_->to(device_);
  model_->train();
  ema_->eval();
  build_optimizer();
  if (resumed_) torch::load(*optimizer_, dir_ + "/optimizer.pt");
}

// Rank 0's state: options, step and, for a resumed run, the optimizer
// state (the weights follow by broadcast).
void Trainer::share_with_followers() {
  Json state = Json::object();
  state["options"] = options_.to_json();
  state["step"] = step_;
  state["resumed"] = resumed_;
  state["checkpoint_world_size"] = checkpoint_world_size_;
  group_->share_from_root("trainer-state", state.dump());
  if (resumed_) {
    std::ostringstream bytes;
    torch::save(*optimizer_, bytes);
    group_->share_from_root("optimizer-state", bytes.str());
  }
}

void Trainer::receive_from_root() {
  const std::string own_bank = options_.texture_bank;
  Json state = Json::parse(group_->share_from_root("trainer-state", ""));
  options_ = TrainOptions::from_json(state.at("options"));
  if (!own_bank.empty()) options_.texture_bank = own_bank;
  step_ = state.at("step").as_int();
  resumed_ = state.at("resumed").as_bool();
  checkpoint_world_size_ = state.at("checkpoint_world_size").as_int();
  model_ = TaptrModel(options_.config);
  ema_ = TaptrModel(options_.config);
  model_->to(device_);
  ema_->to(device_);
  model_->train();
  ema_->eval();
  build_optimizer();
  if (resumed_) {
    std::istringstream bytes(group_->share_from_root("optimizer-state", ""));
    torch::load(*optimizer_, bytes);
  }
}

std::vector<torch::Tensor> Trainer::optimizer_tensors() {
  using Key = std::decay_t<decltype(optimizer_->state())>::key_type;
  std::vector<torch::Tensor> out;
  auto& state = optimizer_->state();
  for (auto& group : optimizer_->param_groups()) {
    for (auto& p : group.params()) {
      auto it = state.find(optimizer_state_key<Key>(p));
      if (it == state.end()) continue;
      auto& s = static_cast<torch::optim::AdamWParamState&>(*it->second);
      out.push_back(s.exp_avg());
      out.push_back(s.exp_avg_sq());
      out.push_back(torch::tensor({s.step()}, torch::kInt64));
    }
  }
  return out;
}

void Trainer::check_ranks_identical() {
  if (!group_) return;
  std::vector<torch::Tensor> weights = state_tensors(model_);
  for (auto& t : state_tensors(ema_)) weights.push_back(t);
  group_->require_identical("weights", weights);
  group_->require_identical("optimizer state", optimizer_tensors());
}

Trainer::~Trainer() = default;

void Trainer::set_long_validation(int64_t clips, int64_t frames) {
  check_long_validation(options_.config, clips, frames);
  if (clips == options_.val_long_clips && frames == options_.val_long_frames) return;
  options_.val_long_clips = clips;
  options_.val_long_frames = frames;
  validation_long_ = make_validation_set(clips, frames, kLongValidationSeed, textures_.get());
}

void Trainer::set_clip_size(int64_t frames, int64_t points, int64_t alternate_frames) {
  check_clip_length(options_.config, frames, alternate_frames);
  if (points < 1) throw Error("training clips need at least 1 point");
  options_.frames = frames;
  options_.alternate_frames = alternate_frames;
  options_.points = points;
}

int64_t Trainer::clip_frames(int64_t step) const {
  // Alternating lengths: long clips for long videos, short ones for more steps per hour.
  return options_.alternate_frames > 0 && step % 2 == 1 ? options_.alternate_frames : options_.frames;
}

void Trainer::set_input_size(int height, int width) {
  model_->set_input_size(height, width);
  ema_->set_input_size(height, width);
  options_.config.input_height = height;
  options_.config.input_width = width;
}

void Trainer::set_matching_loss(double weight) {
  if (!(weight >= 0)) throw Error("the matching-loss weight must be >= 0");
  options_.matching_loss = weight;
}

void Trainer::set_augmentation_probabilities(double paste, double blur, double panning) {
  if (!(paste >= 0 && paste <= 1) || !(blur >= 0 && blur <= 1) || !(panning >= 0 && panning <= 1))
    throw Error("augmentation probabilities must be in [0, 1]");
  options_.augmentation.paste_probability = paste;
  options_.augmentation.blur_probability = blur;
  options_.augmentation.panning_probability = panning;
}

void Trainer::set_learning_rates(double lr, double backbone_lr) {
  if (!(lr > 0 && std::isfinite(lr)) || !(backbone_lr > 0 && std::isfinite(backbone_lr)))
    throw Error("learning rates must be positive");
  options_.lr = lr;
  options_.backbone_lr = backbone_lr;
}

void Trainer::set_clip_shares(double first_visible_queries, double crossing_clips, double ground_crossings,
                              double still_camera_clips, double moving_crossings) {
  for (double share : {first_visible_queries, crossing_clips, ground_crossings, still_camera_clips, moving_crossings})
    if (!(share >= 0 && share <= 1))
      throw Error("clip shares (first-visible queries, crossing clips, ground crossings, still-camera clips, moving "
                  "crossings) must be in [0, 1]");
  options_.first_visible_queries = first_visible_queries;
  options_.crossing_clips = crossing_clips;
  options_.ground_crossings = ground_crossings;
  options_.still_camera_clips = still_camera_clips;
  options_.moving_crossings = moving_crossings;
}

void Trainer::build_optimizer() {
  std::vector<torch::Tensor> body, backbone;
  trainable_.clear();
  for (auto& t : trainable_tensors(model_)) {
    t.tensor.requires_grad_(true);
    (t.backbone ? backbone : body).push_back(t.tensor);
    trainable_.push_back(t.tensor);
  }
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(body, std::make_unique<torch::optim::AdamWOptions>(
                                torch::optim::AdamWOptions(options_.lr).weight_decay(options_.weight_decay)));
  groups.emplace_back(backbone, std::make_unique<torch::optim::AdamWOptions>(
                                    torch::optim::AdamWOptions(options_.backbone_lr).weight_decay(options_.weight_decay)));
  optimizer_ = std::make_unique<torch::optim::AdamW>(groups, torch::optim::AdamWOptions(options_.lr));
}

double Trainer::current_lr_scale() const {
  double scale = 1;
  // Adam's moment estimates start empty: small first steps keep a trained
  // model from being thrown off by them.
  if (options_.warmup_steps > 0 && step_ < options_.warmup_steps)
    scale *= static_cast<double>(step_ + 1) / static_cast<double>(options_.warmup_steps + 1);
  for (auto s : options_.lr_drop_steps)
    if (step_ >= s) scale *= 0.1;
  return scale;
}

void Trainer::update_ema() {
  torch::NoGradGuard no_grad;
  auto src = state_tensors(model_), dst = state_tensors(ema_);
  const double d = options_.ema_decay;
  for (size_t i = 0; i < src.size(); ++i) dst[i].mul_(d).add_(src[i].detach(), 1 - d);
}

StepStats Trainer::train_step() {
  auto t0 = std::chrono::steady_clock::now();
  auto mark = t0;
  auto lap = [&](double& acc) {
    if (device_.is_cuda()) torch::cuda::synchronize();
    auto now = std::chrono::steady_clock::now();
    acc += std::chrono::duration<double>(now - mark).count();
    mark = now;
  };
  const double scale = current_lr_scale();
  auto& groups = optimizer_->param_groups();
  static_cast<torch::optim::AdamWOptions&>(groups[0].options()).lr(options_.lr * scale);
  static_cast<torch::optim::AdamWOptions&>(groups[1].options()).lr(options_.backbone_lr * scale);

  StepStats stats;
  optimizer_->zero_grad();
  const int64_t H = options_.config.input_height, W = options_.config.input_width;
  const int64_t first_clip = static_cast<int64_t>(rank()) * options_.accumulate;
  for (int64_t c = first_clip; c < first_clip + options_.accumulate; ++c) {
    SyntheticVideoOptions vo;
    vo.frames = clip_frames(step_);
    vo.height = H;
    vo.width = W;
    vo.points = options_.points;
    vo.motion_scale = options_.motion_scale;
    vo.textures = textures_.get();
    vo.texture_bank_fraction = options_.texture_fraction;
    vo.first_visible_query_fraction = options_.first_visible_queries;
    vo.still_camera_fraction = options_.still_camera_clips;
    if (options_.real_effects) {
      enable_real_effects(vo);
      vo.crossing_clip_fraction = options_.crossing_clips;
    }
    vo.ground_crossing_fraction = options_.ground_crossings;
    vo.moving_crossing_fraction = options_.moving_crossings;
    SyntheticVideo clip = generate_synthetic_video(vo, stream_seed(options_.seed, step_, c, 1));
    auto gen = at::make_generator<at::CPUGeneratorImpl>(stream_seed(options_.seed, step_, c, 2));
    augment_training_clip(clip, options_.augmentation, gen);
    // Dropout draws from the global generator.
    torch::manual_seed(stream_seed(options_.seed, step_, c, 3));

    auto frames = prepare_frames(clip.video.to(device_), H, W);
    auto norm = torch::tensor({1.0f / static_cast<float>(W - 1), 1.0f / static_cast<float>(H - 1)}).to(device_);
    auto q = clip.queries.to(device_, torch::kFloat32).clone();
    auto queries = torch::cat({q.narrow(1, 0, 1), q.narrow(1, 1, 2) * norm}, 1);
    auto gt = clip.tracks.to(device_, torch::kFloat32) * norm;
    auto occluded = clip.occluded.to(device_, torch::kBool);
    auto qframes = q.select(1, 0).round().to(torch::kLong);
    lap(stats.phases.data_s);

    TrackingLossWeights weights;
    weights.matching = options_.matching_loss;
    UnrolledOutput out;
    UnrolledTiming timing;
    try {
      out = run_unrolled_windows(model_, frames, queries, true, weights.matching > 0, &timing);
    } catch (const NonFiniteError& e) {
      stats.skipped = true;
      stats.skip_reason = e.what();
      break;
    }
    stats.phases.backbone_s += timing.encode.backbone_s + timing.encode.input_proj_s;
    stats.phases.encoder_s += timing.encode.encoder_s;
    stats.phases.query_s += timing.query_s;
    stats.phases.windows_s += timing.windows_s;
    double forward_s = 0;  // the sum of the timing's stages
    lap(forward_s);
    auto loss = tracking_loss(out, gt, occluded, qframes, weights);
    stats.loss += loss.total.item<double>() / options_.accumulate;
    stats.location += loss.location.item<double>() / options_.accumulate;
    stats.visibility += loss.visibility.item<double>() / options_.accumulate;
    stats.matching += loss.matching.item<double>() / options_.accumulate;
    // Checked before the backward pass, which no NaN may reach (see
    // require_finite_grid).
    if (!std::isfinite(stats.loss)) {
      stats.skipped = true;
      stats.skip_reason = "non-finite loss";
      break;
    }
    lap(stats.phases.loss_s);
    (loss.total / static_cast<double>(options_.accumulate)).backward();
    lap(stats.phases.backward_s);
  }
  lap(stats.phases.loss_s);  // a skipped clip's loss
  if (group_) average_gradients(stats);
  lap(stats.phases.allreduce_s);
  if (!stats.skipped) {
    stats.grad_norm = torch::nn::utils::clip_grad_norm_(trainable_, options_.clip_norm);
    stats.skipped = !std::isfinite(stats.grad_norm);
    if (stats.skipped) stats.skip_reason = "non-finite gradient";
  }
  // A non-finite loss or gradient skips the update (one odd clip must not
  // turn every weight into NaN), as mixed-precision training does; several
  // in a row mean the weights themselves have gone bad.
  if (stats.skipped) {
    optimizer_->zero_grad();
    stats.loss = stats.location = stats.visibility = stats.matching = std::nan("");
    if (++consecutive_skips_ >= kMaxSkippedSteps)
      throw Error("training diverged: " + std::to_string(consecutive_skips_) +
                  " steps in a row had a non-finite loss, gradient or sampling location (the last at step " +
                  std::to_string(step_ + 1) + ": " + stats.skip_reason +
                  "); the checkpoint on disk is from before them");
  } else {
    consecutive_skips_ = 0;
    optimizer_->step();
    update_ema();
  }
  lap(stats.phases.update_s);
  ++step_;
  stats.step = step_;
  stats.lr = options_.lr * scale;
  stats.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return stats;
}

// Every rank takes part whether its own clips went well or not: a skip on
// one rank skips the step on all, and the statistics are means over all.
void Trainer::average_gradients(StepStats& stats) {
  group_->report_progress(step_ + 1);
  auto summary = torch::tensor({stats.skipped ? 1.0 : 0.0, stats.loss, stats.location, stats.visibility, stats.matching},
                               torch::kFloat64);
  group_->allreduce_sum(summary);
  const bool skipped_here = stats.skipped;
  stats.skipped = summary[0].item<double>() > 0;
  if (stats.skipped) {
    if (!skipped_here) stats.skip_reason = "a non-finite loss or sampling location on another rank";
    return;
  }
  const double w = static_cast<double>(group_->world_size());
  stats.loss = summary[1].item<double>() / w;
  stats.location = summary[2].item<double>() / w;
  stats.visibility = summary[3].item<double>() / w;
  stats.matching = summary[4].item<double>() / w;
  // A tensor without a gradient on some rank gets zeros there; one without
  // a gradient on every rank stays without (the optimizer skips it).
  auto defined = torch::zeros({static_cast<int64_t>(trainable_.size())}, torch::kFloat64);
  for (size_t i = 0; i < trainable_.size(); ++i)
    if (trainable_[i].grad().defined()) defined[static_cast<int64_t>(i)] = 1.0;
  group_->allreduce_sum(defined);
  std::vector<torch::Tensor> grads;
  for (size_t i = 0; i < trainable_.size(); ++i) {
    if (defined[static_cast<int64_t>(i)].item<double>() == 0) continue;
    auto& t = trainable_[i];
    if (!t.grad().defined()) t.mutable_grad() = torch::zeros_like(t);
    grads.push_back(t.mutable_grad());
  }
  group_->allreduce_mean(grads);
}

Trainer::Validation Trainer::validate() { return validate_on(validation_); }

Trainer::Validation Trainer::validate_long() { return validate_on(validation_long_); }

Trainer::Validation Trainer::validate_on(const std::vector<SyntheticVideo>& clips) {
  std::vector<TapVidMetrics> per_clip;
  for (const auto& v : clips) {
    ClipOptions co;
    co.device = device_;
    auto tracks = track_clip_online(ema_, v.video, v.queries, co);
    per_clip.push_back(compute_tapvid_metrics(v.queries.select(1, 0), v.occluded, v.tracks, tracks.occluded,
                                              tracks.tracks, EvalMode::First));
  }
  auto m = mean_tapvid_metrics(per_clip);
  return {100 * m.average_jaccard, 100 * m.average_pts_within_thresh, 100 * m.occlusion_accuracy};
}

void Trainer::save_checkpoint() {
  if (group_ && !group_->is_root()) return;
  make_directory(dir_);
  std::map<std::string, std::string> meta = {{"taptr.training_step", std::to_string(step_)}};
  save_model_file(dir_ + "/model.safetensors", model_, meta);
  save_model_file(dir_ + "/ema.safetensors", ema_, meta);
  write_file_atomically(dir_ + "/optimizer.pt", [&](std::ostream& out) { torch::save(*optimizer_, out); });
  Json state = Json::object();
  state["options"] = options_.to_json();
  state["step"] = step_;
  state["world_size"] = static_cast<int64_t>(world_size());
  write_text_atomically(dir_ + "/trainer.json", state.dump());
}

void Trainer::export_model(const std::string& path) {
  if (group_ && !group_->is_root()) return;
  save_model_file(path, ema_, {{"taptr.training_step", std::to_string(step_)}});
}

const char* const kTrainingLogHeader =
    "step,loss,location,visibility,lr,step_seconds,val_aj,val_davg,val_oa,matching,val_long_aj,val_long_davg,val_long_oa";

bool extend_training_log_header(const std::string& path) {
  std::ifstream in(path);
  if (!in) return false;
  std::string header;
  std::getline(in, header);
  if (!header.empty() && header.back() == '\r') header.pop_back();  // a log saved with CRLF line ends
  const std::string full = kTrainingLogHeader;
  if (header == full) return false;
  if (header.empty() || full.compare(0, header.size() + 1, header + ",") != 0)
    throw Error(path + " has other columns than a taptr-train log (" + header + ")");
  std::stringstream rest;
  rest << in.rdbuf();
  in.close();
  write_text_atomically(path, full + "\n" + rest.str());
  return true;
}

int64_t trim_training_log(const std::string& path, int64_t step) {
  std::ifstream in(path);
  if (!in) return 0;
  std::string header, line, kept;
  std::getline(in, header);
  kept = header + "\n";
  int64_t dropped = 0;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    long long s = -1;
    try {
      s = std::stoll(line.substr(0, line.find(',')));
    } catch (...) {
      s = -1;  // a torn last line
    }
    if (s >= 1 && s <= step) kept += line + "\n";
    else ++dropped;
  }
  in.close();
  if (dropped > 0) write_text_atomically(path, kept);
  return dropped;
}

}  // namespace taptr
