// Window post-processing: how a decoded window changes the trajectory
// buffers of its frames (official update_query_states).
#pragma once

#include <torch/torch.h>

#include <vector>

#include "taptr/model/point_decoder.h"
#include "taptr/model/taptr_model.h"

namespace taptr {

// The buffers of the S frames of one window, laid out [S, N, .].
struct WindowBuffers {
  std::vector<torch::Tensor> loc_logits;  // per decoder layer [S, N, 4] (E_l)
  std::vector<torch::Tensor> vis_logits;  // per decoder layer [S, N, 3] (V_l)
  torch::Tensor content;                  // [S, N, C] (F)
  torch::Tensor initial_content;          // [S, N, C] (F0)
};

// The buffers after a decoded window: where the update mask [S, N] is set,
// every layer's location and visibility logits are replaced by the window's
// and the content gets the residual between-window delta (element-wise
// dropout in training). Returns new tensors (autograd-friendly).
WindowBuffers updated_window_buffers(TaptrModel& model, const WindowBuffers& in, const DecoderOutput& out,
                                     const torch::Tensor& update_mask, bool training);

}  // namespace taptr
