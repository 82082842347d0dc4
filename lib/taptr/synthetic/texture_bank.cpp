#include "taptr/synthetic/texture_bank.h"

#include <algorithm>
#include <cmath>

#include "taptr/io/safetensors.h"
#include "taptr/runtime/error.h"
#include "taptr/synthetic/random.h"

namespace taptr {

void validate_texture_bank(const TextureBank& bank, const std::string& source) {
  const auto& t = bank.textures;
  if (!t.defined()) throw Error(source + ": texture bank has no tensor \"textures\"");
  if (t.scalar_type() != torch::kUInt8 || t.dim() != 4 || t.size(3) != 3 || t.size(1) != t.size(2))
    throw Error(source + ": tensor \"textures\" must be uint8 [K, S, S, 3] RGB, found " +
                std::string(c10::toString(t.scalar_type())) + " " + c10::str(t.sizes()));
  if (t.size(0) < 1) throw Error(source + ": texture bank holds no texture");
  if (t.size(1) < 16) throw Error(source + ": bank textures must be at least 16x16 pixels, found " + std::to_string(t.size(1)));
  if (!t.is_contiguous() || t.device().type() != torch::kCPU) throw Error(source + ": texture bank must be a contiguous CPU tensor");
}

TextureBank load_texture_bank(const std::string& path) {
  SafetensorsFile f = read_safetensors(path);
  auto it = f.tensors.find("textures");
  if (it == f.tensors.end()) throw Error(path + ": not a texture bank: tensor \"textures\" is missing");
  TextureBank bank{it->second.contiguous(), path};
  validate_texture_bank(bank, path);
  return bank;
}

torch::Tensor bank_texture(const TextureBank& bank, SynthRng& rng, int64_t h, int64_t w) {
  namespace F = torch::nn::functional;
  const int64_t K = bank.textures.size(0), S = bank.textures.size(1);
  const int64_t k = rng.integer(0, K - 1);
  const bool turn = rng.chance(0.5);
  const int64_t ch = turn ? w : h, cw = turn ? h : w;  // crop shape before the quarter turn
  // Bank pixels per output pixel: as large as fits, down to 0.4 of that
  // (zoomed-in crops), so one photo gives many different textures.
  const double r = std::min(double(S) / ch, double(S) / cw) * rng.uniform(0.4, 1.0);
  const int64_t lh = std::clamp<int64_t>(std::llround(ch * r), 2, S);
  const int64_t lw = std::clamp<int64_t>(std::llround(cw * r), 2, S);
  const int64_t y0 = rng.integer(0, S - lh), x0 = rng.integer(0, S - lw);
  auto crop = bank.textures[k].slice(0, y0, y0 + lh).slice(1, x0, x0 + lw).permute({2, 0, 1});
  crop = crop.to(torch::kFloat32).div_(255.0f).unsqueeze(0);
  torch::Tensor out;
  if (lh == ch && lw == cw) {
    out = crop;
  } else if (lh > ch * 3 / 2) {
    // Strong minification: average the covered pixels instead of aliasing.
    out = F::interpolate(crop, F::InterpolateFuncOptions().size(std::vector<int64_t>{ch, cw}).mode(torch::kArea));
  } else {
    out = F::interpolate(crop, F::InterpolateFuncOptions()
                                   .size(std::vector<int64_t>{ch, cw})
                                   .mode(torch::kBilinear)
                                   .align_corners(false));
  }
  out = out[0];
  if (turn) out = out.transpose(1, 2);
  if (rng.chance(0.5)) out = out.flip({2});
  if (rng.chance(0.5)) out = out.flip({1});
  return out.contiguous();
}

}  // namespace taptr
