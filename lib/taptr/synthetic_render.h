// Renders a synthetic scene: each layer by one grid_sample of its texture
// under the inverse per-frame transforms, composited from back to front by
// the layer coverage; then blur, noise and quantisation to uint8.
#pragma once

#include <torch/torch.h>

#include "taptr/synthetic_scene.h"

namespace taptr {

class SynthRng;

struct RenderedScene {
  torch::Tensor video;          // uint8 [T, H, W, 3]
  torch::Tensor visible_layer;  // uint8 [T, H, W]: nearest layer covering the pixel by more than half
};

// `rng` draws the pixel noise only.
RenderedScene render_scene(const Scene& scene, SynthRng& rng);

}  // namespace taptr
