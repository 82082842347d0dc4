// Real-photo textures for the synthetic video generator: square RGB crops
// of photographs (tools/make-texture-bank writes them).
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <string>

namespace taptr {

class SynthRng;

struct TextureBank {
  torch::Tensor textures;  // uint8 [K, S, S, 3] RGB, contiguous
  std::string source;      // where it was read from (for clip metadata)
};

// Reads a safetensors file holding "textures" uint8 [K, S, S, 3] (K >= 1,
// S >= 16). Throws taptr::Error naming the file on anything else.
TextureBank load_texture_bank(const std::string& path);

// Checks a bank built in memory; throws taptr::Error naming `source`.
void validate_texture_bank(const TextureBank& bank, const std::string& source);

// A float32 [3, h, w] texture in [0, 1]: a random crop of a random bank
// texture (random scale, flips and quarter turns), resized to h x w.
torch::Tensor bank_texture(const TextureBank& bank, SynthRng& rng, int64_t h, int64_t w);

}  // namespace taptr
