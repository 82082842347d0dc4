// Training a TAPTR model on synthetic clips: the official procedure
// (reference §10) on one device. One optimizer step accumulates the
// gradients of `accumulate` clips; AdamW with the backbone at its own rate,
// gradient-norm clipping, a step schedule, and an EMA of every weight
// (the EMA weights are the model that is shipped and validated).
//
// Checkpoints (a directory): model.safetensors, ema.safetensors,
// optimizer.pt, trainer.json (options, step, world size). Every random
// number of a step is drawn from generators seeded by (seed, step, clip),
// so a run resumed from a checkpoint takes the same steps as one that never
// stopped.
//
// Data parallel (a DataParallelGroup of W ranks): rank r trains on the
// clips r*accumulate .. (r+1)*accumulate-1 of each step and the gradients
// are averaged over the ranks before clipping, so W ranks x accumulate K
// take the steps of 1 rank x accumulate W*K. Rank 0 alone reads and writes
// the checkpoint directory; the others receive the run's state from it.
#pragma once

#include <torch/torch.h>

#include <memory>
#include <string>
#include <vector>

#include "taptr/io/config.h"
#include "taptr/io/json.h"
#include "taptr/model/taptr_model.h"
#include "taptr/synthetic/video.h"
#include "taptr/training/data_parallel.h"
#include "taptr/training/training_augmentation.h"

namespace taptr {

struct TrainOptions {
  ModelConfig config;                 // architecture of a new run (input size included)
  std::string init_weights;           // a model file a new run starts from (decoder_growth.h); empty = random init
  int64_t steps = 10000;              // optimizer steps in all
  int64_t accumulate = 2;             // clips per optimizer step
  double lr = 2e-4;                   // everything but the backbone
  double backbone_lr = 1e-4;          // the backbone (trained from scratch here)
  double weight_decay = 1e-4;
  double clip_norm = 0.1;             // max gradient norm
  double ema_decay = 0.999;
  std::vector<int64_t> lr_drop_steps; // the rates are multiplied by 0.1 at each
  int64_t warmup_steps = 0;           // the rates rise linearly over the first steps of a new run
                                      // (a run started from a model file with a fresh optimizer)
  int64_t frames = 24;                // training clip length
  int64_t alternate_frames = 0;       // the odd steps' clip length instead; 0 = every step `frames`
  int64_t points = 128;               // points per training clip
  double motion_scale = 1.0;          // of the synthetic camera and object motion
  double matching_loss = 0.0;         // weight of the matching loss (tracking_loss.h); 0 = the official criterion
  uint64_t seed = 0;
  int64_t validate_every = 500;       // steps; 0 = never
  int64_t val_clips = 6;              // fixed validation clips (256x256, 24 frames, 64 points)
  int64_t val_long_clips = 0;         // fixed long validation clips (256x256, val_long_frames, 64 points); 0 = none
  int64_t val_long_frames = 240;
  int64_t checkpoint_every = 100;     // steps
  std::string texture_bank;           // optional real-photo textures
  double texture_fraction = 0.5;      // with a bank: share of layers textured from it
  bool real_effects = false;          // motion blur, JPEG artefacts, crossing occluders (enable_real_effects)
  double first_visible_queries = 0;   // share of points queried at their first visible frame
  double crossing_clips = 0.3;        // with real_effects: share of clips from a still camera with objects crossing
  double still_camera_clips = 0.15;   // share of the other clips whose camera does not move (the generator's default)
  double ground_crossings = 0;        // share of crossing clips over a low-texture ground (needs real_effects)
  double moving_crossings = 0;        // share of crossing clips whose camera moves, gently (needs real_effects)
  AugmentationOptions augmentation;

  Json to_json() const;
  static TrainOptions from_json(const Json& j);
};

// Wall-clock seconds of the phases of one training step, summed over its
// clips. The forward phases are those of UnrolledTiming; backward is the
// whole backward pass (autograd runs it in one call).
struct StepPhases {
  double data_s = 0;       // clip generation, augmentation, frame preparation
  double backbone_s = 0;   // the backbone and the input projection
  double encoder_s = 0;    // the deformable encoder
  double query_s = 0;      // query content, the matching loss's correlation
  double windows_s = 0;    // decoder features and the sliding windows
  double loss_s = 0;       // the tracking loss
  double backward_s = 0;   // the backward pass
  double allreduce_s = 0;  // averaging gradients over the ranks
  double update_s = 0;     // gradient clipping, the optimizer, the EMA
};

struct StepStats {
  int64_t step = 0;  // steps done after this one
  double loss = 0, location = 0, visibility = 0, matching = 0;  // means over the step's clips
  double lr = 0;
  double seconds = 0;  // wall time of the step
  double grad_norm = 0;  // before clipping (0 when skipped before the backward pass)
  bool skipped = false;  // the weights were not updated, for skip_reason:
  std::string skip_reason;  // a non-finite loss, gradient or sampling location
  StepPhases phases;
};

class Trainer {
 public:
  // A new run in an empty (or absent) directory, or resumes the checkpoint
  // found there (its options win, except `steps`, which may be extended,
  // and a non-empty `texture_bank` path).
  // With a group, every rank passes the same options (checked) and rank 0's
  // checkpoint is the run's; weights, EMA and optimizer state are broadcast
  // from rank 0 and compared by checksum.
  Trainer(const TrainOptions& options, const std::string& directory, torch::Device device = torch::kCPU,
          std::shared_ptr<DataParallelGroup> group = nullptr);
  ~Trainer();

  bool resumed() const { return resumed_; }
  // The world size the checkpoint was written with (1 for a new run or a
  // checkpoint from before data parallelism).
  int64_t checkpoint_world_size() const { return checkpoint_world_size_; }
  int world_size() const { return group_ ? group_->world_size() : 1; }
  int rank() const { return group_ ? group_->rank() : 0; }
  int64_t step() const { return step_; }
  const TrainOptions& options() const { return options_; }

  // A new learning-rate schedule, e.g. when a resumed run is extended.
  void set_lr_drop_steps(const std::vector<int64_t>& steps) { options_.lr_drop_steps = steps; }
  // New base learning rates (the warm-up and the drops still scale them)
  // from the next step on, e.g. when resuming; both must be positive.
  void set_learning_rates(double lr, double backbone_lr);
  // Longer clips or more points from here on (a later training stage);
  // the validation set does not change.
  void set_clip_size(int64_t frames, int64_t points, int64_t alternate_frames);
  // The clip length of a step: `frames`, or `alternate_frames` on odd steps when set.
  int64_t clip_frames(int64_t step) const;
  // Another model input size from here on (a later stage at a higher
  // resolution): training clips are generated at it, validation and the
  // exported model use it.
  void set_input_size(int height, int width);
  // The weight of the matching loss from here on (0 = the official criterion).
  void set_matching_loss(double weight);
  // The optional official augmentations (paste, blur, camera panning) from here on.
  void set_augmentation_probabilities(double paste, double blur, double panning);
  // The shares of the clip recipe from the next step on: points queried at
  // their first visible frame, still-camera crossing clips (with
  // real_effects), of those, clips over a low-texture ground, and of the
  // other clips, those from a still camera.
  void set_clip_shares(double first_visible_queries, double crossing_clips, double ground_crossings,
                       double still_camera_clips, double moving_crossings);
  // Another long validation set from here on (0 clips = none).
  void set_long_validation(int64_t clips, int64_t frames);

  // One optimizer step. A non-finite loss, gradient or training sampling
  // location (NonFiniteError) skips the update (stats.skipped; the step
  // still counts, so the data stay those of the step number); five such
  // steps in a row throw.
  StepStats train_step();
  // Fails on every rank unless all ranks hold the same weights, EMA weights
  // and optimizer state (a no-op without a group).
  void check_ranks_identical();
  // Mean 'first'-mode AJ / delta_avg / OA (x100) of the EMA model on the
  // fixed validation clips.
  struct Validation {
    double aj = 0, davg = 0, oa = 0;
  };
  Validation validate();
  // The same on the long validation clips: drift and visibility over many
  // windows, which 24-frame clips (five windows) do not show.
  bool has_long_validation() const { return !validation_long_.empty(); }
  Validation validate_long();
  // Rank 0 writes; the other ranks do nothing.
  void save_checkpoint();
  // Writes the EMA weights as a model file.
  void export_model(const std::string& path);

  TaptrModel& model() { return model_; }
  TaptrModel& ema_model() { return ema_; }

 private:
  void build_optimizer();
  void load_from_directory(const TrainOptions& options);
  void receive_from_root();
  void share_with_followers();
  std::vector<torch::Tensor> optimizer_tensors();
  void average_gradients(StepStats& stats);
  void update_ema();
  double current_lr_scale() const;

  TrainOptions options_;
  std::string dir_;
  torch::Device device_;
  bool resumed_ = false;
  int64_t checkpoint_world_size_ = 1;
  std::shared_ptr<DataParallelGroup> group_;
  int64_t step_ = 0;
  // Steps skipped in a row (StepStats::skipped); train_step throws at
  // kMaxSkippedSteps.
  int consecutive_skips_ = 0;
  static constexpr int kMaxSkippedSteps = 5;
  TaptrModel model_{nullptr}, ema_{nullptr};
  std::vector<torch::Tensor> trainable_;
  std::vector<bool> trainable_backbone_;
  std::unique_ptr<torch::optim::AdamW> optimizer_;
  std::unique_ptr<TextureBank> textures_;
  Validation validate_on(const std::vector<SyntheticVideo>& clips);

  std::vector<SyntheticVideo> validation_, validation_long_;
};

// Drops the lines of train-log.csv after `step` (steps logged after the
// last checkpoint of a run that was stopped, taken again on resumption) and
// torn lines; returns how many were dropped. A missing log is no error.
int64_t trim_training_log(const std::string& path, int64_t step);

// The columns of train-log.csv. A log whose header is a shorter version of
// it (a run started before columns were added) gets this header; its old
// lines keep their fields (the new columns read as empty). Returns whether
// the header was rewritten; a missing log is no error.
extern const char* const kTrainingLogHeader;
bool extend_training_log_header(const std::string& path);

}  // namespace taptr
