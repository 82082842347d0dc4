// The architecture of a TAPTR model. Field names are the official config
// names (config/TAPTR.py of the official code) so that a model file's
// "taptr.config" metadata reads like the official args; backbone_base_width,
// corr_radius and input_size are ours (the official code hard-codes them).
#pragma once

#include <string>
#include <vector>

#include "taptr/io/json.h"

namespace taptr {

struct ModelConfig {
  std::string backbone = "resnet50";  // resnet18 | resnet34 | resnet50 | resnet101
  int backbone_base_width = 64;       // channels of the stem; 64 = torchvision widths
  int hidden_dim = 256;
  int dim_feedforward = 2048;
  int enc_layers = 2;
  int dec_layers = 6;
  int nheads = 8;
  int num_feature_levels = 4;
  int enc_n_points = 4;
  int dec_n_points = 4;
  double pe_temperatureH = 10;
  double pe_temperatureW = 10;
  double transformer_pe_temperature = 10;
  int sliding_window_size = 8;
  int sliding_window_stride = 4;
  std::vector<int> return_interm_indices = {0, 1, 2, 3};
  double dropout_update_query_between_window = 0.6;
  int corr_radius = 3;
  int input_height = 512;  // "input_size": [H, W], the resolution frames are resized to
  int input_width = 512;
  std::string format = "official-v1";

  // Missing keys keep the official defaults; unknown keys, wrong types and
  // inconsistent values throw taptr::Error naming `source` and the key.
  static ModelConfig from_json(const Json& j, const std::string& source);
  static ModelConfig from_json_text(const std::string& text, const std::string& source);
  Json to_json() const;
  void validate(const std::string& source) const;

  // Named configurations: "full" (the official TAPTR v1), "tiny-r18" (the
  // size of the reference fixtures). Throws for an unknown name.
  static ModelConfig named(const std::string& name);
  static std::vector<std::string> names();

  bool backbone_is_bottleneck() const { return backbone == "resnet50" || backbone == "resnet101"; }
  // Channels of ResNet stage k (0..3) output.
  int backbone_channels(int stage) const;
  int corr_samples_per_level() const { return (2 * corr_radius + 1) * (2 * corr_radius + 1); }
};

}  // namespace taptr
