#include "taptr/model/cost_volume.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <string>

#include "taptr/model/finite_grid.h"
#include "taptr/model/kernels/bilinear_grid.h"
#include "taptr/model/kernels/fast_linear.h"
#include "taptr/model/kernels/local_correlation_cpu.h"
#include "taptr/runtime/error.h"
#include "taptr/runtime/training_kernels.h"

namespace taptr {

CostVolumeImpl::CostVolumeImpl(const ModelConfig& c) : radius_(c.corr_radius), channels_(c.hidden_dim) {
  if (radius_ < 0 || radius_ > kMaxGridRadius)
    throw Error("cost volume: corr_radius " + std::to_string(radius_) + " is outside [0, " +
                std::to_string(kMaxGridRadius) + "]");
  fmap_mappers = register_module("fmap_mappers", torch::nn::ModuleList());
  for (int l = 0; l < c.num_feature_levels; ++l) {
    mappers_.emplace_back(torch::nn::Conv2d(torch::nn::Conv2dOptions(c.hidden_dim, c.hidden_dim, 1)));
    fmap_mappers->push_back(mappers_.back());
  }
}

std::vector<torch::Tensor> CostVolumeImpl::map_memory(const torch::Tensor& memory, const FeatureLevels& levels) {
  std::vector<torch::Tensor> maps;
  for (int64_t l = 0; l < levels.count(); ++l) {
    auto tokens = memory.narrow(0, levels.starts[l], levels.size(l));  // [HW, C]
    // A 1x1 convolution is a linear map of the channels of every token.
    auto w = mappers_[l]->weight.view({channels_, channels_});
    auto mapped = linear_rows(tokens, w, mappers_[l]->bias);
    maps.push_back(mapped.t().reshape({channels_, levels.heights[l], levels.widths[l]}));
  }
  return maps;
}

CostVolumeImpl::Prepared CostVolumeImpl::prepare(const std::vector<std::vector<torch::Tensor>>& maps,
                                                 const torch::Tensor& queries, Method method,
                                                 int64_t max_volume_values) const {
  Prepared p;
  p.S = queries.size(0);
  p.N = queries.size(1);
  p.H0 = maps.at(0).at(0).size(1);
  p.W0 = maps.at(0).at(0).size(2);
  for (const auto& m : maps.at(0)) {
    p.heights.push_back(m.size(1));
    p.widths.push_back(m.size(2));
  }
  if (method == Method::automatic) {
    const bool grad = torch::GradMode::is_enabled() &&
                      (queries.requires_grad() || maps.at(0).at(0).requires_grad());
    int64_t total = 0;
    for (const auto& m : maps.at(0)) total += p.S * p.N * m.size(1) * m.size(2);
    if ((!grad || training_kernels()) && queries.device().is_cpu() && queries.scalar_type() == torch::kFloat32)
      method = Method::local;
    else
      method = total > max_volume_values ? Method::features : Method::volumes;
  }
  p.method = method;
  if (method == Method::local) {
    if (!queries.device().is_cpu() || queries.scalar_type() != torch::kFloat32)
      throw Error("cost volume: the local method runs on float32 CPU tensors only");
    p.queries = queries.contiguous();
    for (const auto& frame : maps) {
      std::vector<torch::Tensor> frame_rows, frame_maps;
      // map_memory's maps are views of [H*W, C] rows: no copy here.
      for (const auto& m : frame) {
        frame_rows.push_back(m.permute({1, 2, 0}).contiguous().view({-1, channels_}));
        frame_maps.push_back(m.detach());
      }
      p.rows.push_back(std::move(frame_rows));
      torch::NoGradGuard no_grad;  // the planes are read, never differentiated
      p.planes.push_back(local_correlation_planes(frame_maps, radius_));
    }
    return p;
  }
  if (method == Method::features) {
    p.maps = maps;
    p.queries = queries;
    return p;
  }
  const double scale = 1.0 / std::sqrt(static_cast<double>(channels_));
  for (size_t l = 0; l < maps[0].size(); ++l) {
    const int64_t H = maps[0][l].size(1), W = maps[0][l].size(2);
    const bool grad = torch::GradMode::is_enabled() && (queries.requires_grad() || maps[0][l].requires_grad());
    torch::Tensor volume;
    if (grad) {  // training: the same products, differentiable
      std::vector<torch::Tensor> frame_maps;
      for (int64_t s = 0; s < p.S; ++s) frame_maps.push_back(maps[s][l].reshape({channels_, H * W}));
      volume = torch::bmm(queries, torch::stack(frame_maps, 0)) * scale;
    } else {
      volume = torch::empty({p.S, p.N, H * W}, queries.options());
      for (int64_t s = 0; s < p.S; ++s) {  // [N, C] x [C, HW]: each query against its own frame
        auto slice = volume[s];
        torch::mm_out(slice, queries[s], maps[s][l].reshape({channels_, H * W}));
      }
      volume.mul_(scale);
    }
    p.volumes.push_back(volume.view({p.S * p.N, 1, H, W}));
  }
  return p;
}

namespace {

// Border-padded, align-corners bilinear samples of the correlation volumes
// on the (2r+1)^2 grid around each centre: what grid_sample computes, without
// building the grid (all samples of a point share their fractional part).
torch::Tensor sample_volumes_cpu(const std::vector<torch::Tensor>& volumes, const torch::Tensor& cx_in,
                                 const torch::Tensor& cy_in, int64_t radius, int64_t S, int64_t N) {
  const int64_t K = 2 * radius + 1, L = static_cast<int64_t>(volumes.size());
  auto cx = cx_in.contiguous(), cy = cy_in.contiguous();
  auto out = torch::empty({S, N, L * K * K}, cx.options());
  const float* xs = cx.data_ptr<float>();
  const float* ys = cy.data_ptr<float>();
  float* o = out.data_ptr<float>();
  std::vector<const float*> vol(L);
  std::vector<int64_t> hs(L), ws(L);
  for (int64_t l = 0; l < L; ++l) {
    vol[l] = volumes[l].data_ptr<float>();
    hs[l] = volumes[l].size(2);
    ws[l] = volumes[l].size(3);
  }
  at::parallel_for(0, S * N, 64, [&](int64_t begin, int64_t end) {
    for (int64_t sn = begin; sn < end; ++sn) {
      for (int64_t l = 0; l < L; ++l) {
        const int64_t H = hs[l], W = ws[l];
        const float* v = vol[l] + sn * H * W;
        const float div = static_cast<float>(int64_t(1) << l);
        float* dst = o + sn * L * K * K + l * K * K;
        const float cxl = xs[sn] / div, cyl = ys[sn] / div;
        const int64_t ix = static_cast<int64_t>(std::floor(cxl)), iy = static_cast<int64_t>(std::floor(cyl));
        if (grid_inside(ix, iy, W, H, radius)) {
          const float fx = cxl - static_cast<float>(ix), fy = cyl - static_cast<float>(iy);
          sample_grid_inside([&](int64_t b) { return v + (iy - radius + b) * W + (ix - radius); }, fx, fy, radius, dst);
        } else {
          sample_grid_clamped([&](int64_t x, int64_t y) { return v[y * W + x]; }, cxl, cyl, W, H, radius, dst);
        }
      }
    }
  });
  return out;
}

}  // namespace

torch::Tensor CostVolumeImpl::sample(const Prepared& p, const torch::Tensor& reference, bool swap_hw) const {
  if (p.method == Method::features) return sample(p.maps, p.queries, reference, swap_hw);
  if (p.method == Method::local) {
    auto cx = reference.select(-1, 0) * static_cast<double>((swap_hw ? p.H0 : p.W0) - 1);
    auto cy = reference.select(-1, 1) * static_cast<double>((swap_hw ? p.W0 : p.H0) - 1);
    const float scale = static_cast<float>(1.0 / std::sqrt(static_cast<double>(channels_)));
    const bool grad = torch::GradMode::is_enabled() &&
                      (cx.requires_grad() || cy.requires_grad() || p.queries.requires_grad() || p.rows[0][0].requires_grad());
    if (grad) {
      require_finite_grid(torch::stack({cx, cy}, -1), true, "the cost-volume sampling");
      return local_correlation_differentiable(p.rows, p.planes, p.heights, p.widths, p.queries, cx, cy, radius_, scale);
    }
    return local_correlation_cpu(p.rows, p.planes, p.heights, p.widths, p.queries, cx, cy, radius_, scale);
  }
  const bool grad = torch::GradMode::is_enabled() && (reference.requires_grad() || p.volumes[0].requires_grad());
  if (!grad && reference.device().is_cpu() && reference.scalar_type() == torch::kFloat32) {
    auto cx = reference.select(-1, 0) * static_cast<double>((swap_hw ? p.H0 : p.W0) - 1);
    auto cy = reference.select(-1, 1) * static_cast<double>((swap_hw ? p.W0 : p.H0) - 1);
    return sample_volumes_cpu(p.volumes, cx, cy, radius_, p.S, p.N);
  }
  namespace F = torch::nn::functional;
  const int64_t K = 2 * radius_ + 1;
  auto opts = reference.options();
  auto x = reference.select(-1, 0), y = reference.select(-1, 1);
  auto cx = x * static_cast<double>((swap_hw ? p.H0 : p.W0) - 1);
  auto cy = y * static_cast<double>((swap_hw ? p.W0 : p.H0) - 1);
  auto d = torch::arange(-radius_, radius_ + 1, opts);
  auto dx = d.view({K, 1}).expand({K, K}).reshape({-1});
  auto dy = d.view({1, K}).expand({K, K}).reshape({-1});
  std::vector<torch::Tensor> out;
  for (size_t l = 0; l < p.volumes.size(); ++l) {
    const int64_t H = p.volumes[l].size(2), W = p.volumes[l].size(3);
    const double div = std::pow(2.0, static_cast<double>(l));
    auto px = (cx / div).unsqueeze(-1) + dx;  // [S, N, K*K]
    auto py = (cy / div).unsqueeze(-1) + dy;
    auto gx = W > 1 ? px * (2.0 / static_cast<double>(W - 1)) - 1 : torch::zeros_like(px);
    auto gy = H > 1 ? py * (2.0 / static_cast<double>(H - 1)) - 1 : torch::zeros_like(py);
    auto grid = torch::stack({gx, gy}, -1).view({p.S * p.N, 1, K * K, 2});
    require_finite_grid(grid, p.volumes[l], "the cost-volume sampling");
    auto v = F::grid_sample(p.volumes[l], grid,
                            F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kBorder).align_corners(true));
    out.push_back(v.view({p.S, p.N, K * K}));
  }
  return torch::cat(out, -1);
}

torch::Tensor CostVolumeImpl::sample(const std::vector<std::vector<torch::Tensor>>& maps, const torch::Tensor& queries,
                                     const torch::Tensor& reference, bool swap_hw) const {
  namespace F = torch::nn::functional;
  const int64_t S = queries.size(0);
  const int64_t K = 2 * radius_ + 1;
  auto opts = queries.options();
  const int64_t H0 = maps.at(0).at(0).size(1), W0 = maps.at(0).at(0).size(2);
  auto x = reference.select(-1, 0), y = reference.select(-1, 1);
  // Sampling centre in level-0 pixels (pixel centres at integers).
  auto cx = x * static_cast<double>((swap_hw ? H0 : W0) - 1);
  auto cy = y * static_cast<double>((swap_hw ? W0 : H0) - 1);
  // Offsets: x is the slow index, y the fast one (the official order).
  auto d = torch::arange(-radius_, radius_ + 1, opts);
  auto dx = d.view({K, 1}).expand({K, K}).reshape({-1});
  auto dy = d.view({1, K}).expand({K, K}).reshape({-1});
  const double scale = 1.0 / std::sqrt(static_cast<double>(channels_));
  const size_t L = maps.at(0).size();
  std::vector<torch::Tensor> levels_out;
  for (size_t l = 0; l < L; ++l) {
    const int64_t H = maps[0][l].size(1), W = maps[0][l].size(2);
    const double div = std::pow(2.0, static_cast<double>(l));
    auto px = (cx / div).unsqueeze(-1) + dx;  // [S, N, K*K]
    auto py = (cy / div).unsqueeze(-1) + dy;
    // align_corners=True normalisation: pixel 0 -> -1, pixel size-1 -> +1.
    auto gx = W > 1 ? px * (2.0 / static_cast<double>(W - 1)) - 1 : torch::zeros_like(px);
    auto gy = H > 1 ? py * (2.0 / static_cast<double>(H - 1)) - 1 : torch::zeros_like(py);
    auto grid = torch::stack({gx, gy}, -1);  // [S, N, K*K, 2]
    for (int64_t s = 0; s < S; ++s) require_finite_grid(grid[s], maps[s][l], "the cost-volume sampling");
    std::vector<torch::Tensor> frames;
    for (int64_t s = 0; s < S; ++s) {
      // Sampling the features and then correlating equals sampling the
      // correlation volume (bilinear interpolation is linear).
      auto feats = F::grid_sample(maps[s][l].unsqueeze(0), grid[s].unsqueeze(0),
                                  F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kBorder).align_corners(true));
      // feats [1, C, N, K*K] . queries [N, C] -> [N, K*K]
      frames.push_back(torch::einsum("cnk,nc->nk", {feats[0], queries[s]}) * scale);
    }
    levels_out.push_back(torch::stack(frames, 0));
  }
  return torch::cat(levels_out, -1);
}

}  // namespace taptr
