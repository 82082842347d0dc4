#include "taptr/model/window_update.h"

namespace taptr {

WindowBuffers updated_window_buffers(TaptrModel& model, const WindowBuffers& in, const DecoderOutput& out,
                                     const torch::Tensor& update_mask, bool training) {
  auto u = update_mask.unsqueeze(-1);
  WindowBuffers res;
  for (size_t l = 0; l < in.loc_logits.size(); ++l) {
    res.loc_logits.push_back(torch::where(u, out.loc_logits[l], in.loc_logits[l]));
    res.vis_logits.push_back(torch::where(u, out.vis_logits[l], in.vis_logits[l]));
  }
  auto delta = model->between_window_delta(in.initial_content, in.content, out.hidden.back());
  const double p = model->config().dropout_update_query_between_window;
  if (training && p > 0) delta = torch::dropout(delta, p, true);
  res.content = in.content + delta * u.to(delta.scalar_type());
  res.initial_content = in.initial_content;
  return res;
}

}  // namespace taptr
