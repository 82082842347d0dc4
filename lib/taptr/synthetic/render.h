// Renders a synthetic scene: each layer by one grid_sample of its texture
// under the inverse per-frame transforms, composited from back to front by
// the layer coverage; then blur, noise and quantisation to uint8.
#pragma once

#include <torch/torch.h>

#include "taptr/synthetic/scene.h"

namespace taptr {

class SynthRng;

struct RenderedScene {
  torch::Tensor video;          // uint8 [T, H, W, 3]
  torch::Tensor visible_layer;  // uint8 [T, H, W]: nearest layer covering the pixel by more than half
};

// `rng` draws the pixel noise only. With scene.motion_exposure > 0 the
// layers are rendered at 3 sub-frame times and averaged (visible_layer stays
// that of the frame time); with scene.jpeg_quality > 0 the frames go
// through jpeg_artefacts.
RenderedScene render_scene(const Scene& scene, SynthRng& rng);

// JPEG-like compression of uint8 [T, H, W, 3] RGB frames, LibTorch only:
// YCbCr, chroma 4:2:0, each 8x8 block's DCT quantised with the standard
// tables scaled to `quality` (1-100, as libjpeg), and back. Deterministic.
torch::Tensor jpeg_artefacts(const torch::Tensor& video, double quality);

}  // namespace taptr
