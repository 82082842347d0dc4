// Model configurations and synthetic-clip options shared by the tests.
#pragma once

#include "taptr/io/config.h"
#include "taptr/synthetic/video.h"

namespace taptr_test {

// The shipped architecture ("small") shrunk so that a training step on a
// tiny clip takes a fraction of a second.
inline taptr::ModelConfig tiny_training_config() {
  taptr::ModelConfig c = taptr::ModelConfig::named("small");
  c.backbone_base_width = 16;
  c.hidden_dim = 32;
  c.dim_feedforward = 64;
  c.nheads = 2;
  c.dec_layers = 2;
  c.input_height = c.input_width = 64;
  return c;
}

// A configuration far from the named ones: every size parameter changed
// (ResNet-34, 3 feature levels, 3 heads, a 6-frame window of stride 3, a
// non-square input).
inline taptr::ModelConfig far_config() {
  taptr::ModelConfig c;
  c.backbone = "resnet34";
  c.backbone_base_width = 16;
  c.hidden_dim = 96;
  c.dim_feedforward = 80;
  c.enc_layers = 1;
  c.dec_layers = 2;
  c.nheads = 3;
  c.num_feature_levels = 3;
  c.return_interm_indices = {1, 2, 3};
  c.enc_n_points = 2;
  c.dec_n_points = 3;
  c.sliding_window_size = 6;
  c.sliding_window_stride = 3;
  c.corr_radius = 2;
  c.pe_temperatureH = 20;
  c.transformer_pe_temperature = 100;
  c.input_height = 64;
  c.input_width = 96;
  return c;
}

// Synthetic clips small enough for unit tests: 12 frames of 80x64, 96 points.
inline taptr::SyntheticVideoOptions small_synthetic_options() {
  taptr::SyntheticVideoOptions o;
  o.frames = 12;
  o.height = 64;
  o.width = 80;
  o.points = 96;
  return o;
}

}  // namespace taptr_test
