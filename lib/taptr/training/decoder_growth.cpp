#include "taptr/training/decoder_growth.h"

#include <map>
#include <regex>

#include "taptr/runtime/error.h"

namespace taptr {

namespace {

std::map<std::string, torch::Tensor> named_state(TaptrModel& m) {
  std::map<std::string, torch::Tensor> out;
  for (auto& p : m->named_parameters(true)) out.emplace(p.key(), p.value());
  for (auto& b : m->named_buffers(true)) out.emplace(b.key(), b.value());
  return out;
}

bool same_architecture_but_depth(ModelConfig a, ModelConfig b) {
  a.dec_layers = b.dec_layers = 0;
  a.input_height = b.input_height = a.input_width = b.input_width = 0;
  return a.to_json().dump() == b.to_json().dump();
}

}  // namespace

void copy_into_deeper_decoder(TaptrModel& trained, TaptrModel& deeper) {
  const auto& from_cfg = trained->config();
  const auto& to_cfg = deeper->config();
  if (!same_architecture_but_depth(from_cfg, to_cfg))
    throw Error("a deeper decoder needs the same architecture otherwise (only dec_layers and the input size may differ)");
  if (to_cfg.dec_layers < from_cfg.dec_layers)
    throw Error("cannot remove decoder layers (" + std::to_string(from_cfg.dec_layers) + " -> " +
                std::to_string(to_cfg.dec_layers) + ")");
  const auto from = named_state(trained);
  const std::string last = std::to_string(from_cfg.dec_layers - 1);
  // The per-layer entries: decoder layers and both head lists (and their
  // aliases under the model's top level).
  static const std::regex per_layer(R"(^(.*(?:decoder\.layers|bbox_embed|class_embed))\.(\d+)\.(.+)$)");
  torch::NoGradGuard no_grad;
  for (auto& [name, dst] : named_state(deeper)) {
    std::string src_name = name;
    std::smatch m;
    if (std::regex_match(name, m, per_layer) && std::stoi(m[2].str()) >= from_cfg.dec_layers)
      src_name = m[1].str() + "." + last + "." + m[3].str();
    const auto it = from.find(src_name);
    if (it == from.end() || !it->second.sizes().equals(dst.sizes()))
      throw Error("no trained weight of the same shape for " + name);
    dst.copy_(it->second);
  }
}

}  // namespace taptr
