// Initialisation for training from scratch, as the official code does it
// (xavier-uniform transformer weights, the 8-direction pattern for the
// deformable-attention offsets, class bias -log(99), zero last box layer),
// plus what the official code gets from ImageNet instead: a kaiming-normal
// backbone whose frozen BatchNorms start as the identity.
#pragma once

#include <torch/torch.h>

#include <string>
#include <vector>

#include "taptr/model/taptr_model.h"

namespace taptr {

void initialize_for_training(TaptrModel& model, uint64_t seed);

// What the optimizer updates: every parameter once (the aliased heads are
// one tensor under two names), and the scale/shift of the backbone's
// frozen BatchNorms (buffers in the state_dict, trained here because there
// is no pretrained backbone to freeze). Names are state_dict keys.
struct TrainableTensor {
  std::string name;
  torch::Tensor tensor;
  bool backbone;
};
std::vector<TrainableTensor> trainable_tensors(TaptrModel& model);

}  // namespace taptr
