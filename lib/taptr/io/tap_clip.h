// TAP clips: safetensors holding "video" uint8 [T, H, W, 3] RGB and
// "queries" float32 [N, 3] rows (t, x, y) in pixels (pixel centres at
// integers). Other tensors (ground truth, references) are carried along.
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>

namespace taptr {

struct TapClip {
  torch::Tensor video;    // uint8 [T, H, W, 3]
  torch::Tensor queries;  // float32 [N, 3]
  std::map<std::string, torch::Tensor> extra;
  std::map<std::string, std::string> metadata;
};

// Reads and validates a clip: shapes and dtypes, at least one frame, query
// frames integral and inside the clip, query coordinates finite and inside
// the frame. Errors name the file, the tensor and the query row.
TapClip read_tap_clip(const std::string& path);

// Checks queries [N, 3] against a video of T frames of H x W; throws
// taptr::Error naming `source` and the first bad row.
void validate_queries(const torch::Tensor& queries, int64_t T, int64_t H, int64_t W, const std::string& source);

}  // namespace taptr
