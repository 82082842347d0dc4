// Procedural textures for the synthetic video generator. A tracker can only
// follow a point whose neighbourhood is distinctive, so a texture is built
// from structure at every scale that never repeats: colour noise summed over
// octaves (random phase at each), then random antialiased shapes (discs,
// boxes, rings, lines, soft spots, small stripe and checker pieces) from a
// random palette, then a fine grain.
#pragma once

#include <torch/torch.h>

#include <cstdint>

namespace taptr {

class SynthRng;

// float32 [3, h, w] RGB in [0, 1], contiguous.
torch::Tensor procedural_texture(SynthRng& rng, int64_t h, int64_t w);

// A low-texture ground (asphalt, gravel, grass): one colour with a faint
// grain and a few small marks. float32 [3, h, w] RGB in [0, 1], contiguous.
// Still cameras over such ground are where a point is easiest to drag off
// by a person walking past.
torch::Tensor ground_texture(SynthRng& rng, int64_t h, int64_t w);

// float32 [channels, h, w], roughly zero mean and unit spread: uniform noise
// at the coarsest grid (at most `coarsest` cells a side), upsampled octave by
// octave (each level twice the resolution) with noise of weight
// persistence^level added at each, down to cells of 2^finest_level pixels.
torch::Tensor octave_noise(SynthRng& rng, int64_t channels, int64_t h, int64_t w, int64_t coarsest,
                           int64_t finest_level, double persistence);

}  // namespace taptr
