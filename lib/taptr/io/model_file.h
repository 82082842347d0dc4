// Model files: safetensors with the official state_dict names and the
// architecture config as JSON in metadata "taptr.config".
#pragma once

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "taptr/io/config.h"
#include "taptr/model/taptr_model.h"

namespace taptr {

// Loads and validates a model file: the config must parse, every tensor the
// config implies must be present with the right shape, nothing else may be,
// values must be finite, and aliased copies must agree. F32, F16, BF16 and
// F64 tensors load as float32. Errors name the file and the tensor.
TaptrModel load_model_file(const std::string& path);

// The state_dict names and shapes of a model of `config`, found without
// initialising its weights (their memory is reserved, not written): what load_model_file
// checks a file against before it builds the model (which for the largest
// configs takes minutes and gigabytes). Empty when this LibTorch cannot do
// it that way (then the file is checked after building, as before).
std::vector<std::pair<std::string, std::vector<int64_t>>> expected_state_shapes(const ModelConfig& config);

// Writes a model (all state_dict entries, float32) and its config.
void save_model_file(const std::string& path, TaptrModel& model,
                     const std::map<std::string, std::string>& extra_metadata = {});

// A model of the given config with random weights (deterministic from seed),
// for benchmarks and tests.
TaptrModel random_model(const ModelConfig& config, uint64_t seed = 0);

// The shipped default model: $TAPTR_DEFAULT_MODEL if set, else the
// installed copy (<datadir>/gst-taptr/models), else the copy in the source
// tree this library was built from. Throws taptr::Error naming the places
// looked at when none exists.
std::string default_model_path();

// "default" (default_model_path()), an existing file path, or a named config
// ("full", ...) with random weights. Throws taptr::Error for anything else.
TaptrModel load_model_spec(const std::string& spec);

}  // namespace taptr
