#include "taptr/training/model_init.h"

#include <cmath>
#include <set>

#include "taptr/model/mlp.h"
#include "taptr/model/ms_deform_attn.h"

namespace taptr {

namespace {

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}
bool starts_with(const std::string& s, const std::string& prefix) { return s.rfind(prefix, 0) == 0; }

// Standard deformable-attention offset bias: head h looks along the angle
// 2*pi*h/heads, point p at distance p+1 (in units of the level's cells).
void init_offset_bias(torch::Tensor bias, int64_t heads, int64_t levels, int64_t points) {
  auto b = bias.view({heads, levels, points, 2});
  for (int64_t h = 0; h < heads; ++h) {
    const double a = 2 * M_PI * h / heads;
    double cx = std::cos(a), cy = std::sin(a);
    const double m = std::max(std::abs(cx), std::abs(cy));
    cx /= m;
    cy /= m;
    for (int64_t l = 0; l < levels; ++l)
      for (int64_t p = 0; p < points; ++p) {
        b[h][l][p][0] = cx * (p + 1);
        b[h][l][p][1] = cy * (p + 1);
      }
  }
}

}  // namespace

void initialize_for_training(TaptrModel& model, uint64_t seed) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(seed);
  const ModelConfig& c = model->config();
  for (auto& p : model->named_parameters(true)) {
    const std::string& n = p.key();
    auto& t = p.value();
    if (starts_with(n, "backbone.")) {
      if (t.dim() == 4) torch::nn::init::kaiming_normal_(t, 0.0, torch::kFanOut, torch::kReLU);
      else if (ends_with(n, "weight")) torch::nn::init::kaiming_uniform_(t, std::sqrt(5.0));
      else t.zero_();
    } else if (n.find(".norm") != std::string::npos || (starts_with(n, "input_proj.") && t.dim() == 1)) {
      // LayerNorm / GroupNorm: identity.
      if (ends_with(n, "weight")) t.fill_(1);
      else t.zero_();
    } else if (ends_with(n, "level_embed")) {
      torch::nn::init::normal_(t);
    } else if (t.dim() >= 2) {
      torch::nn::init::xavier_uniform_(t);
    } else {
      t.zero_();
    }
  }
  // Deformable attention: offsets from the bias pattern only, uniform weights.
  for (auto& m : model->named_modules("", false)) {
    auto* attn = m.value()->as<MSDeformAttnImpl>();
    if (!attn) continue;
    const bool enc = starts_with(m.key(), "transformer.encoder.");
    attn->sampling_offsets->weight.zero_();
    init_offset_bias(attn->sampling_offsets->bias, c.nheads, c.num_feature_levels, enc ? c.enc_n_points : c.dec_n_points);
    attn->attention_weights->weight.zero_();
    attn->attention_weights->bias.zero_();
  }
  const double prior_bias = -std::log((1 - 0.01) / 0.01);
  auto& dec = model->transformer->decoder;
  for (size_t l = 0; l < dec->class_embed->size(); ++l) {
    dec->class_embed[l]->as<torch::nn::LinearImpl>()->bias.fill_(prior_bias);
    auto* box = dec->bbox_embed[l]->as<MLPImpl>();
    auto* last = box->layers[box->layers->size() - 1]->as<torch::nn::LinearImpl>();
    last->weight.zero_();
    last->bias.zero_();
  }
  // Without a pretrained backbone the cost volume would start as a random
  // bilinear form of the query and frame features, and nothing tells the
  // decoder where the point went. Initialised this way it is a feature
  // similarity from the first step: the query content is the mean of its
  // level features, the correlation query its positive part, and the frame
  // maps are the features themselves.
  {
    const int64_t C = c.hidden_dim, L = c.num_feature_levels;
    auto eye = torch::eye(C);
    auto& init = model->transformer->query_feature_initializer;
    init->weight.copy_(eye.repeat({1, L}) / static_cast<double>(L));
    init->bias.zero_();
    auto& proj = dec->corr_query_proj;
    for (size_t i : {0, 2}) {
      auto* lin = proj[i]->as<torch::nn::LinearImpl>();
      lin->weight.copy_(eye);
      lin->bias.zero_();
    }
    for (auto& m : dec->corr_block->fmap_mappers->children()) {
      auto* conv = m->as<torch::nn::Conv2dImpl>();
      conv->weight.copy_(eye.view({C, C, 1, 1}));
      conv->bias.zero_();
    }
  }
  // Frozen BatchNorms as the identity; the last one of each residual branch
  // starts small so that the deep stack starts close to the identity.
  for (auto& b : model->named_buffers(true)) {
    const std::string& n = b.key();
    if (!starts_with(n, "backbone.")) continue;
    if (ends_with(n, "running_mean")) b.value().zero_();
    else if (ends_with(n, "running_var")) b.value().fill_(1 - 1e-5);
    else if (ends_with(n, ".weight")) {
      const bool branch_end = (c.backbone_is_bottleneck() ? ends_with(n, "bn3.weight") : ends_with(n, "bn2.weight")) &&
                              n.find(".layer") != std::string::npos;
      b.value().fill_(branch_end ? 0.2 : 1.0);
    } else if (ends_with(n, ".bias")) b.value().zero_();
  }
}

std::vector<TrainableTensor> trainable_tensors(TaptrModel& model) {
  std::vector<TrainableTensor> out;
  std::set<const void*> seen;
  for (auto& p : model->named_parameters(true)) {
    if (!seen.insert(p.value().unsafeGetTensorImpl()).second) continue;
    out.push_back({p.key(), p.value(), starts_with(p.key(), "backbone.")});
  }
  for (auto& b : model->named_buffers(true)) {
    const std::string& n = b.key();
    if (!starts_with(n, "backbone.") || !(ends_with(n, ".weight") || ends_with(n, ".bias"))) continue;
    if (!seen.insert(b.value().unsafeGetTensorImpl()).second) continue;
    b.value().requires_grad_(true);
    out.push_back({n, b.value(), true});
  }
  return out;
}

}  // namespace taptr
