// A deeper point decoder started from a trained model: the trained layers
// keep their weights and each added layer (with its location and visibility
// heads) starts as a copy of the last trained one, so training goes on from
// a model that already tracks instead of from scratch.
#pragma once

#include "taptr/model/taptr_model.h"

namespace taptr {

// Copies every weight of `trained` into `deeper`, whose config must equal
// trained's except for more decoder layers and another input size (no weight
// depends on it). Decoder layers and heads beyond trained's copy its last
// ones. Throws taptr::Error when the architectures differ otherwise.
void copy_into_deeper_decoder(TaptrModel& trained, TaptrModel& deeper);

}  // namespace taptr
