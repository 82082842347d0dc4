#include "taptr/io/tap_clip.h"

#include <cmath>
#include <sstream>

#include "taptr/io/safetensors.h"
#include "taptr/runtime/error.h"

namespace taptr {

void validate_queries(const torch::Tensor& queries, int64_t T, int64_t H, int64_t W, const std::string& source) {
  if (queries.dim() != 2 || queries.size(1) != 3)
    throw Error(source + ": tensor \"queries\" must have shape [N, 3] (t, x, y)");
  if (queries.size(0) == 0) throw Error(source + ": tensor \"queries\" holds no points");
  auto q = queries.to(torch::kFloat64).contiguous();
  auto a = q.accessor<double, 2>();
  for (int64_t n = 0; n < q.size(0); ++n) {
    const double t = a[n][0], x = a[n][1], y = a[n][2];
    std::ostringstream row;
    row << source << ": query " << n << " (t=" << t << ", x=" << x << ", y=" << y << "): ";
    if (!std::isfinite(t) || !std::isfinite(x) || !std::isfinite(y)) throw Error(row.str() + "not a finite number");
    if (t != std::floor(t) || t < 0 || t >= static_cast<double>(T))
      throw Error(row.str() + "query frame must be an integer in [0, " + std::to_string(T - 1) + "]");
    if (x < 0 || x > static_cast<double>(W - 1) || y < 0 || y > static_cast<double>(H - 1))
      throw Error(row.str() + "outside the " + std::to_string(W) + "x" + std::to_string(H) +
                  " frame (x in [0, " + std::to_string(W - 1) + "], y in [0, " + std::to_string(H - 1) + "])");
  }
}

TapClip read_tap_clip(const std::string& path) {
  SafetensorsFile f = read_safetensors(path);
  TapClip clip;
  auto v = f.tensors.find("video");
  if (v == f.tensors.end()) throw Error(path + ": not a TAP clip: tensor \"video\" is missing");
  auto q = f.tensors.find("queries");
  if (q == f.tensors.end()) throw Error(path + ": not a TAP clip: tensor \"queries\" is missing");
  clip.video = v->second;
  if (clip.video.scalar_type() != torch::kUInt8 || clip.video.dim() != 4 || clip.video.size(3) != 3)
    throw Error(path + ": tensor \"video\" must be uint8 [T, H, W, 3] RGB, found " +
                std::string(c10::toString(clip.video.scalar_type())) + " " + c10::str(clip.video.sizes()));
  const int64_t T = clip.video.size(0), H = clip.video.size(1), W = clip.video.size(2);
  if (T < 1 || H < 2 || W < 2) throw Error(path + ": tensor \"video\" is empty or smaller than 2x2 pixels");
  if (q->second.scalar_type() != torch::kFloat32 && q->second.scalar_type() != torch::kFloat64)
    throw Error(path + ": tensor \"queries\" must be float32 [N, 3]");
  clip.queries = q->second.to(torch::kFloat32);
  validate_queries(clip.queries, T, H, W, path);
  for (auto& kv : f.tensors)
    if (kv.first != "video" && kv.first != "queries") clip.extra[kv.first] = kv.second;
  clip.metadata = f.metadata;
  return clip;
}

}  // namespace taptr
