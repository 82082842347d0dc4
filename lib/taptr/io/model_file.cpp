#include "taptr/io/model_file.h"

#include <c10/core/impl/LocalDispatchKeySet.h>

#include <cstdio>
#include <cstdlib>

#include <set>
#include <sstream>

#include <sys/stat.h>

#include "taptr/io/safetensors.h"
#include "taptr/runtime/error.h"

namespace taptr {

namespace {

std::string shape_str(c10::IntArrayRef s) {
  std::ostringstream o;
  o << "[";
  for (size_t i = 0; i < s.size(); ++i) o << (i ? ", " : "") << s[i];
  o << "]";
  return o.str();
}

bool is_float_dtype(torch::ScalarType t) {
  return t == torch::kFloat32 || t == torch::kFloat16 || t == torch::kBFloat16 || t == torch::kFloat64;
}

// All state_dict entries of a model: parameters, then buffers.
std::vector<std::pair<std::string, torch::Tensor>> state_entries(torch::nn::Module& m) {
  std::vector<std::pair<std::string, torch::Tensor>> out;
  for (const auto& p : m.named_parameters(true)) out.emplace_back(p.key(), p.value());
  for (const auto& b : m.named_buffers(true)) out.emplace_back(b.key(), b.value());
  return out;
}

// A lower bound of the values a model of `c` holds: the weights of the
// linear layers of its encoder and decoder layers alone (every model has
// them; the backbone, norms and heads come on top). A double: the largest
// configs reach 1e11.
double minimum_values(const ModelConfig& c) {
  const double d = c.hidden_dim, ff = c.dim_feedforward, h = c.nheads, levels = c.num_feature_levels;
  // deformable attention: value and output projections, sampling offsets (x, y) and weights
  const double enc_layer = 2 * d * d + 3 * d * h * levels * c.enc_n_points + 2 * d * ff;
  // deformable cross-attention, spatial and temporal self-attention (in and out projections), FFN
  const double dec_layer = 2 * d * d + 3 * d * h * levels * c.dec_n_points + 2 * 4 * d * d + 2 * d * ff;
  return c.enc_layers * enc_layer + c.dec_layers * dec_layer;
}

// Every tensor the config implies, present with its shape and a float
// dtype, and nothing else: the checks that need no values.
void check_tensor_list(const std::string& path, const SafetensorsFile& file,
                       const std::vector<std::pair<std::string, std::vector<int64_t>>>& expected) {
  std::set<std::string> names;
  for (const auto& e : expected) {
    names.insert(e.first);
    auto f = file.tensors.find(e.first);
    if (f == file.tensors.end())
      throw Error(path + ": tensor \"" + e.first + "\" is missing (expected shape " + shape_str(e.second) +
                  " for the config in taptr.config)");
    if (!is_float_dtype(f->second.scalar_type()))
      throw Error(path + ": tensor \"" + e.first + "\": dtype " + safetensors_dtype_name(f->second.scalar_type()) +
                  ", expected F32, F16, BF16 or F64");
    if (f->second.sizes() != c10::IntArrayRef(e.second))
      throw Error(path + ": tensor \"" + e.first + "\": shape " + shape_str(f->second.sizes()) +
                  " does not match the config (expected " + shape_str(e.second) + ")");
  }
  for (const auto& t : file.tensors)
    if (!names.count(t.first))
      throw Error(path + ": unexpected tensor \"" + t.first + "\" (shape " + shape_str(t.second.sizes()) +
                  ") is not part of the model described by taptr.config");
}

}  // namespace

std::vector<std::pair<std::string, std::vector<int64_t>>> expected_state_shapes(const ModelConfig& config) {
  std::vector<std::pair<std::string, std::vector<int64_t>>> out;
  // With the meta backend in this thread's dispatch keys, the initialisers
  // run as no-ops, so the weights' memory is reserved but not written (the
  // factories still return CPU tensors; a C library told to fill new blocks,
  // MALLOC_PERTURB_, does write it). The guard's own exit leaves a
  // backend bit behind in LibTorch 1.13, after which every CPU op would
  // dispatch to the meta backend: the saved key set is put back as it was.
  const auto saved = c10::impl::tls_local_dispatch_key_set();
  try {
    c10::impl::IncludeDispatchKeyGuard meta(c10::DispatchKey::Meta);
    torch::NoGradGuard no_grad;
    TaptrModel model(config);
    for (auto& e : state_entries(*model)) out.emplace_back(e.first, e.second.sizes().vec());
  } catch (const std::exception&) {
    out.clear();  // an op this LibTorch cannot run that way, or no address space: check after building
  }
  c10::impl::_force_tls_local_dispatch_key_set(saved);
  return out;
}

TaptrModel load_model_file(const std::string& path) {
  SafetensorsFile file = read_safetensors(path);
  auto it = file.metadata.find("taptr.config");
  if (it == file.metadata.end())
    throw Error(path + ": not a TAPTR model file: metadata \"taptr.config\" is missing");
  ModelConfig config = ModelConfig::from_json_text(it->second, path);

  // Before the model is built (allocated and initialised: minutes and
  // gigabytes for the largest configs): a file too small for its config
  // fails at once. The tensors' byte ranges are checked by the reader, their
  // names and shapes against the built model below.
  double values = 0;
  for (const auto& t : file.tensors) values += static_cast<double>(t.second.numel());
  const double needed = minimum_values(config);
  if (values < needed) {
    char buf[512];
    std::snprintf(buf, sizeof buf,
                  ": taptr.config describes a model of at least %.0f values (hidden_dim %d, dim_feedforward %d, "
                  "%d encoder and %d decoder layers), but the file's tensors hold %.0f: not that model's weights",
                  needed, config.hidden_dim, config.dim_feedforward, config.enc_layers, config.dec_layers, values);
    throw Error(path + buf);
  }
  // Then every name, shape and dtype, still before the model is built.
  const auto expected = expected_state_shapes(config);
  if (!expected.empty()) check_tensor_list(path, file, expected);

  TaptrModel model(config);
  torch::NoGradGuard no_grad;
  std::map<const void*, std::string> first_name_of_storage;
  std::set<std::string> used;
  for (auto& entry : state_entries(*model)) {
    const std::string& name = entry.first;
    torch::Tensor& target = entry.second;
    auto f = file.tensors.find(name);
    if (f == file.tensors.end())
      throw Error(path + ": tensor \"" + name + "\" is missing (expected shape " + shape_str(target.sizes()) +
                  " for the config in taptr.config)");
    const torch::Tensor& src = f->second;
    if (!is_float_dtype(src.scalar_type()))
      throw Error(path + ": tensor \"" + name + "\": dtype " + safetensors_dtype_name(src.scalar_type()) +
                  ", expected F32, F16, BF16 or F64");
    if (src.sizes() != target.sizes())
      throw Error(path + ": tensor \"" + name + "\": shape " + shape_str(src.sizes()) + " does not match the config (expected " +
                  shape_str(target.sizes()) + ")");
    auto value = src.to(torch::kFloat32);
    if (!torch::isfinite(value).all().item<bool>())
      throw Error(path + ": tensor \"" + name + "\" holds non-finite values (NaN or Inf)");
    used.insert(name);
    const void* storage = target.data_ptr();
    auto seen = first_name_of_storage.find(storage);
    if (seen != first_name_of_storage.end()) {
      // Aliased copy of a tensor already loaded (the duplicated heads).
      if (!torch::equal(target, value))
        throw Error(path + ": tensors \"" + seen->second + "\" and \"" + name +
                    "\" must be identical (they are the same module in the model) but differ");
      continue;
    }
    first_name_of_storage[storage] = name;
    target.copy_(value);
  }
  for (const auto& t : file.tensors)
    if (!used.count(t.first))
      throw Error(path + ": unexpected tensor \"" + t.first + "\" (shape " + shape_str(t.second.sizes()) +
                  ") is not part of the model described by taptr.config");
  model->eval();
  return model;
}

void save_model_file(const std::string& path, TaptrModel& model, const std::map<std::string, std::string>& extra_metadata) {
  std::map<std::string, torch::Tensor> tensors;
  for (auto& entry : state_entries(*model)) tensors[entry.first] = entry.second.detach().to(torch::kCPU, torch::kFloat32);
  std::map<std::string, std::string> meta = extra_metadata;
  meta["taptr.config"] = model->config().to_json().dump();
  meta["format"] = "pt";
  write_safetensors(path, tensors, meta);
}

TaptrModel random_model(const ModelConfig& config, uint64_t seed) {
  torch::manual_seed(seed);
  TaptrModel model(config);
  torch::NoGradGuard no_grad;
  // Plausible statistics for the frozen BatchNorms and non-zero heads, so a
  // random model exercises every path with O(1) activations.
  for (auto& b : model->named_buffers(true)) {
    const std::string& n = b.key();
    if (n.size() >= 11 && n.compare(n.size() - 11, 11, "running_var") == 0) b.value().uniform_(0.5, 1.5);
    else if (n.size() >= 12 && n.compare(n.size() - 12, 12, "running_mean") == 0) b.value().uniform_(-0.1, 0.1);
    else if (n.size() >= 6 && n.compare(n.size() - 6, 6, "weight") == 0) b.value().uniform_(0.2, 0.5);
    else b.value().uniform_(-0.1, 0.1);
  }
  model->eval();
  return model;
}

std::string default_model_path() {
  struct stat st;
  if (const char* env = std::getenv("TAPTR_DEFAULT_MODEL"); env && *env) {
    if (::stat(env, &st) != 0) throw Error(std::string("TAPTR_DEFAULT_MODEL=") + env + ": no such file");
    return env;
  }
  const std::string file = TAPTR_DEFAULT_MODEL_NAME;
  const std::string places[] = {std::string(TAPTR_INSTALLED_MODEL_DIR) + "/" + file,
                                std::string(TAPTR_SOURCE_MODEL_DIR) + "/" + file};
  for (const auto& p : places)
    if (::stat(p.c_str(), &st) == 0) return p;
  throw Error("the default model " + file + " is in neither " + places[0] + " nor " + places[1] +
              " (set TAPTR_DEFAULT_MODEL or pass a model file)");
}

TaptrModel load_model_spec(const std::string& spec) {
  struct stat st;
  if (spec == "default") return load_model_file(default_model_path());
  if (::stat(spec.c_str(), &st) == 0) return load_model_file(spec);
  for (const auto& n : ModelConfig::names())
    if (spec == n) return random_model(ModelConfig::named(n));
  throw Error("model \"" + spec + "\": no such file, and not a named config (" +
              [] {
                std::string s;
                for (const auto& n : ModelConfig::names()) s += (s.empty() ? "" : ", ") + n;
                return s;
              }() +
              ")");
}

}  // namespace taptr
