#include "taptr/io/config.h"

#include <cmath>
#include <set>

#include "taptr/runtime/error.h"

namespace taptr {

namespace {

const std::set<std::string> kBackbones = {"resnet18", "resnet34", "resnet50", "resnet101"};

// An integer config value that fits an int (no silent narrowing).
int as_int32(const Json& v) {
  const int64_t x = v.as_int();
  if (x < -(int64_t(1) << 31) || x >= (int64_t(1) << 31)) throw JsonError("integer " + std::to_string(x) + " is out of range");
  return static_cast<int>(x);
}

}  // namespace

ModelConfig ModelConfig::from_json_text(const std::string& text, const std::string& source) {
  Json j;
  try {
    j = Json::parse(text);
  } catch (const JsonError& e) {
    throw Error(source + ": model config (metadata taptr.config) is not valid JSON: " + e.what());
  }
  return from_json(j, source);
}

ModelConfig ModelConfig::from_json(const Json& j, const std::string& source) {
  if (!j.is_object()) throw Error(source + ": model config must be a JSON object");
  ModelConfig c;
  for (const auto& kv : j.as_object()) {
    const std::string& k = kv.first;
    const Json& v = kv.second;
    try {
      if (k == "backbone") c.backbone = v.as_string();
      else if (k == "backbone_base_width") c.backbone_base_width = as_int32(v);
      else if (k == "hidden_dim") c.hidden_dim = as_int32(v);
      else if (k == "dim_feedforward") c.dim_feedforward = as_int32(v);
      else if (k == "enc_layers") c.enc_layers = as_int32(v);
      else if (k == "dec_layers") c.dec_layers = as_int32(v);
      else if (k == "nheads") c.nheads = as_int32(v);
      else if (k == "num_feature_levels") c.num_feature_levels = as_int32(v);
      else if (k == "enc_n_points") c.enc_n_points = as_int32(v);
      else if (k == "dec_n_points") c.dec_n_points = as_int32(v);
      else if (k == "pe_temperatureH") c.pe_temperatureH = v.as_number();
      else if (k == "pe_temperatureW") c.pe_temperatureW = v.as_number();
      else if (k == "transformer_pe_temperature") c.transformer_pe_temperature = v.as_number();
      else if (k == "sliding_window_size") c.sliding_window_size = as_int32(v);
      else if (k == "sliding_window_stride") c.sliding_window_stride = as_int32(v);
      else if (k == "return_interm_indices") {
        c.return_interm_indices.clear();
        for (const auto& e : v.as_array()) c.return_interm_indices.push_back(as_int32(e));
      } else if (k == "dropout_update_query_between_window") c.dropout_update_query_between_window = v.as_number();
      else if (k == "corr_radius") c.corr_radius = as_int32(v);
      else if (k == "input_size") {
        const auto& a = v.as_array();
        if (a.size() != 2) throw JsonError("must be [height, width]");
        c.input_height = as_int32(a[0]);
        c.input_width = as_int32(a[1]);
      } else if (k == "format") c.format = v.as_string();
      else throw Error(source + ": unknown model config key \"" + k + "\"");
    } catch (const JsonError& e) {
      throw Error(source + ": model config key \"" + k + "\": " + e.what());
    }
  }
  c.validate(source);
  return c;
}

Json ModelConfig::to_json() const {
  Json j = Json::object();
  j["backbone"] = Json(backbone);
  j["backbone_base_width"] = Json(backbone_base_width);
  j["hidden_dim"] = Json(hidden_dim);
  j["dim_feedforward"] = Json(dim_feedforward);
  j["enc_layers"] = Json(enc_layers);
  j["dec_layers"] = Json(dec_layers);
  j["nheads"] = Json(nheads);
  j["num_feature_levels"] = Json(num_feature_levels);
  j["enc_n_points"] = Json(enc_n_points);
  j["dec_n_points"] = Json(dec_n_points);
  j["pe_temperatureH"] = Json(pe_temperatureH);
  j["pe_temperatureW"] = Json(pe_temperatureW);
  j["transformer_pe_temperature"] = Json(transformer_pe_temperature);
  j["sliding_window_size"] = Json(sliding_window_size);
  j["sliding_window_stride"] = Json(sliding_window_stride);
  Json idx = Json::array();
  for (int i : return_interm_indices) idx.push_back(Json(i));
  j["return_interm_indices"] = idx;
  j["dropout_update_query_between_window"] = Json(dropout_update_query_between_window);
  j["corr_radius"] = Json(corr_radius);
  Json size = Json::array();
  size.push_back(Json(input_height));
  size.push_back(Json(input_width));
  j["input_size"] = size;
  j["format"] = Json(format);
  return j;
}

void ModelConfig::validate(const std::string& source) const {
  auto bad = [&](const std::string& what) { return Error(source + ": model config: " + what); };
  if (!kBackbones.count(backbone))
    throw bad("backbone \"" + backbone + "\" is not one of resnet18, resnet34, resnet50, resnet101");
  if (format != "official-v1") throw bad("format \"" + format + "\" is not \"official-v1\"");
  if (backbone_base_width < 8 || backbone_base_width > 256 || backbone_base_width % 8 != 0)
    throw bad("backbone_base_width " + std::to_string(backbone_base_width) + " must be a multiple of 8 in [8, 256]");
  if (hidden_dim < 32 || hidden_dim % 32 != 0)
    throw bad("hidden_dim " + std::to_string(hidden_dim) + " must be a positive multiple of 32 (GroupNorm with 32 groups)");
  if (nheads < 1 || hidden_dim % nheads != 0)
    throw bad("hidden_dim " + std::to_string(hidden_dim) + " is not divisible by nheads " + std::to_string(nheads));
  if (hidden_dim > 4096) throw bad("hidden_dim must be at most 4096");
  if (nheads > 64) throw bad("nheads must be at most 64");
  if (dim_feedforward < 1 || dim_feedforward > 65536) throw bad("dim_feedforward must be in [1, 65536]");
  if (enc_layers < 0 || enc_layers > 64) throw bad("enc_layers must be in [0, 64]");
  if (dec_layers < 1 || dec_layers > 64) throw bad("dec_layers must be in [1, 64]");
  if (enc_n_points < 1 || dec_n_points < 1 || enc_n_points > 64 || dec_n_points > 64)
    throw bad("enc_n_points and dec_n_points must be in [1, 64]");
  if (return_interm_indices.empty() || return_interm_indices.size() > 4) throw bad("return_interm_indices must list 1 to 4 stages");
  for (size_t i = 0; i < return_interm_indices.size(); ++i) {
    int s = return_interm_indices[i];
    if (s < 0 || s > 3 || (i > 0 && s <= return_interm_indices[i - 1]))
      throw bad("return_interm_indices must be increasing stage indices in [0, 3]");
  }
  if (num_feature_levels != static_cast<int>(return_interm_indices.size()))
    throw bad("num_feature_levels " + std::to_string(num_feature_levels) + " differs from the " +
              std::to_string(return_interm_indices.size()) +
              " backbone stages of return_interm_indices (extra convolution levels are not supported)");
  for (double t : {pe_temperatureH, pe_temperatureW, transformer_pe_temperature})
    if (!(t > 0) || !std::isfinite(t)) throw bad("temperatures must be positive finite numbers");
  if (sliding_window_size < 2 || sliding_window_size > 64) throw bad("sliding_window_size must be in [2, 64]");
  if (sliding_window_stride < 1 || sliding_window_stride > sliding_window_size)
    throw bad("sliding_window_stride must be in [1, sliding_window_size]");
  if (!(dropout_update_query_between_window >= 0 && dropout_update_query_between_window < 1))
    throw bad("dropout_update_query_between_window must be in [0, 1)");
  if (corr_radius < 0 || corr_radius > 16) throw bad("corr_radius must be in [0, 16]");
  if (input_height < 32 || input_width < 32 || input_height > 4096 || input_width > 4096)
    throw bad("input_size must be within [32, 4096] pixels per side");
}

int ModelConfig::backbone_channels(int stage) const {
  const int expansion = backbone_is_bottleneck() ? 4 : 1;
  return backbone_base_width * (1 << stage) * expansion;
}

ModelConfig ModelConfig::named(const std::string& name) {
  ModelConfig c;
  if (name == "full") return c;
  if (name == "tiny-r18") {
    c.backbone = "resnet18";
    c.hidden_dim = 64;
    c.dim_feedforward = 128;
    c.dec_layers = 3;
    c.nheads = 4;
    c.input_height = c.input_width = 128;
    return c;
  }
  if (name == "small") {
    // The shipped default model's architecture (docs/training.md): sized
    // for >= 25 frames/s with 256 points on a 2-core CPU.
    c.backbone = "resnet18";
    c.backbone_base_width = 32;
    c.hidden_dim = 64;
    c.dim_feedforward = 256;
    c.enc_layers = 1;
    c.dec_layers = 3;
    c.nheads = 4;
    c.input_height = c.input_width = 128;
    return c;
  }
  throw Error("unknown model config \"" + name + "\" (known: full, tiny-r18, small)");
}

std::vector<std::string> ModelConfig::names() { return {"full", "tiny-r18", "small"}; }

}  // namespace taptr
