// The scene behind a synthetic clip: its layers (textures, per-frame
// transforms, lighting) and post effects, drawn at random from the options.
// Rendering (render.h) and the ground truth (video.cpp)
// both read this one description, so they agree by construction.
#pragma once

#include <torch/torch.h>

#include <array>
#include <cstdint>
#include <vector>

#include "taptr/synthetic/video.h"

namespace taptr {

class SynthRng;

// A 3x3 matrix (row-major) acting on homogeneous 2-D points.
struct Mat3 {
  std::array<double, 9> m{1, 0, 0, 0, 1, 0, 0, 0, 1};

  static Mat3 translation(double tx, double ty) { return {{1, 0, tx, 0, 1, ty, 0, 0, 1}}; }
  Mat3 operator*(const Mat3& o) const;
  Mat3 inverse() const;  // throws taptr::Error when singular
  // (x, y) -> (ox, oy), dividing by the homogeneous coordinate.
  void apply(double x, double y, double& ox, double& oy) const {
    const double w = m[6] * x + m[7] * y + m[8];
    ox = (m[0] * x + m[1] * y + m[2]) / w;
    oy = (m[3] * x + m[4] * y + m[5]) / w;
  }
};

struct SceneLayer {
  // float32 [3, h, w] (the background, opaque) or [4, h, w] (an object:
  // RGB and coverage), contiguous; texture pixel centres at integers.
  torch::Tensor texture;
  std::vector<Mat3> forward;  // per frame: texture pixel -> image pixel
  std::vector<Mat3> inverse;  // per frame: image pixel -> texture pixel
  std::vector<std::array<float, 3>> gain;  // per frame and channel: colour * gain + bias
  std::vector<float> bias;
  bool from_bank = false;
  // Objects: the coverage is 0 outside this radius (texture pixels) around
  // the texture centre.
  double extent = 0;

  // Coverage of the texture at texture point (u, v): bilinear, 0 outside,
  // as grid_sample (align_corners, zero padding) computes it; 1 for the
  // background.
  double texture_alpha(double u, double v) const;
  // Coverage of this layer at image point (x, y) of frame t.
  double alpha_at(int64_t t, double x, double y) const {
    if (texture.size(0) == 3) return 1.0;
    double u, v;
    inverse[static_cast<size_t>(t)].apply(x, y, u, v);
    return texture_alpha(u, v);
  }
  bool opaque() const { return texture.size(0) == 3; }
};

struct Scene {
  int64_t frames = 0, height = 0, width = 0;
  std::vector<SceneLayer> layers;  // [0] background, then the objects from far to near
  double blur_sigma = 0;           // Gaussian blur of the frames, pixels (0: none)
  double noise_sigma = 0;          // pixel noise, grey levels of 255 (0: none)
  double motion_exposure = 0;      // motion blur: the shutter is open this share of a frame interval (0: none)
  double jpeg_quality = 0;         // JPEG-like artefacts at this quality, 1-100 (0: none)
  bool crossing = false;           // a still camera with objects crossing the view
  bool ground = false;             // its background a low-texture ground (ground_texture)
  bool moving_crossing = false;    // a crossing clip whose camera moves after all (moving_crossing_fraction)
};

// Draws a scene; options must be valid (validate_synthetic_options).
Scene make_scene(const SyntheticVideoOptions& options, SynthRng& rng);

// A smooth random function of the frame: Catmull-Rom through N(0, amplitude^2)
// values at keyframes every `spacing` frames.
std::vector<double> smooth_wobble(SynthRng& rng, int64_t frames, double spacing, double amplitude);

}  // namespace taptr
