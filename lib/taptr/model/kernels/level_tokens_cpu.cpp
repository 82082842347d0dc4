#include "taptr/model/kernels/level_tokens_cpu.h"

#include <ATen/Parallel.h>

#include <algorithm>

#include "taptr/model/kernels/cpu_inference.h"
#include "taptr/runtime/error.h"

namespace taptr {

namespace {

constexpr int64_t kBlock = 8;  // positions and channels per tile: a tile stays in L1

torch::Tensor tokens_by_tensor_ops(const std::vector<torch::Tensor>& maps) {
  std::vector<torch::Tensor> tokens;
  for (const auto& m : maps) tokens.push_back(m.flatten(2).transpose(1, 2));
  return torch::cat(tokens, 1);
}

// One level of one batch element: [C, HW] into rows [HW, C] of `out`
// (row stride C), positions [p_begin, p_end).
void transpose_level(const float* in, int64_t C, int64_t HW, int64_t p_begin, int64_t p_end, float* out) {
  for (int64_t p0 = p_begin; p0 < p_end; p0 += kBlock) {
    const int64_t p1 = std::min(p_end, p0 + kBlock);
    for (int64_t c0 = 0; c0 < C; c0 += kBlock) {
      const int64_t c1 = std::min(C, c0 + kBlock);
      for (int64_t p = p0; p < p1; ++p)
        for (int64_t c = c0; c < c1; ++c) out[p * C + c] = in[c * HW + p];
    }
  }
}

}  // namespace

torch::Tensor level_tokens(const std::vector<torch::Tensor>& maps) {
  if (maps.empty()) throw Error("level tokens: no feature levels");
  const auto& first = maps.front();
  bool direct = true;
  for (const auto& m : maps)
    direct = direct && m.dim() == 4 && m.is_contiguous() && cpu_float_inference(m, m) && m.size(0) == first.size(0) &&
             m.size(1) == first.size(1);
  if (!direct) return tokens_by_tensor_ops(maps);

  const int64_t B = first.size(0), C = first.size(1);
  std::vector<int64_t> starts;
  int64_t tokens = 0;
  for (const auto& m : maps) {
    starts.push_back(tokens);
    tokens += m.size(2) * m.size(3);
  }
  auto out = torch::empty({B, tokens, C}, first.options());
  float* o = out.data_ptr<float>();
  // Tasks of 64 positions of one level of one batch element.
  struct Task {
    int64_t b, level, p_begin, p_end;
  };
  std::vector<Task> tasks;
  for (int64_t b = 0; b < B; ++b)
    for (size_t l = 0; l < maps.size(); ++l) {
      const int64_t HW = maps[l].size(2) * maps[l].size(3);
      for (int64_t p = 0; p < HW; p += 64) tasks.push_back({b, static_cast<int64_t>(l), p, std::min(HW, p + 64)});
    }
  at::parallel_for(0, static_cast<int64_t>(tasks.size()), 8, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      const Task& t = tasks[i];
      const auto& m = maps[t.level];
      const int64_t HW = m.size(2) * m.size(3);
      transpose_level(m.data_ptr<float>() + t.b * C * HW, C, HW, t.p_begin, t.p_end,
                      o + (t.b * tokens + starts[t.level]) * C);
    }
  });
  return out;
}

}  // namespace taptr
