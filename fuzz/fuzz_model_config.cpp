// libFuzzer harness of the model config: the JSON text of a model file's
// "taptr.config" metadata -> taptr::ModelConfig::from_json_text (the JSON
// parser of lib/taptr/io/json.cpp, then the key and value checks of
// lib/taptr/io/config.cpp). The input bytes are the JSON text.
//
// A taptr::Error naming the source is a correct rejection (a taptr::JsonError
// from Json::parse alone too); any other exception, a crash, a sanitizer
// report, a hang or runaway memory is a bug. What parses must survive
// Json::dump -> Json::parse, and an accepted config ModelConfig::to_json ->
// from_json, unchanged.
#include <cstdint>
#include <cstring>
#include <exception>
#include <string>

#include "fuzz_common.h"
#include "taptr/io/config.h"
#include "taptr/io/json.h"
#include "taptr/runtime/error.h"

namespace {

const char kSource[] = "fuzz-model.safetensors";

void check_json_round_trip(const taptr::Json& j) {
  std::string text;
  try {
    text = j.dump();
  } catch (const std::exception& e) {
    fuzz::die(std::string("Json::dump failed on a parsed value: ") + e.what());
  }
  taptr::Json back;
  try {
    back = taptr::Json::parse(text);
  } catch (const std::exception& e) {
    fuzz::die(std::string("Json::parse refused what Json::dump wrote: ") + e.what() + "\n" + text);
  }
  fuzz::check(back == j, "JSON value changed in dump -> parse: " + text);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);

  // The JSON parser on its own.
  try {
    check_json_round_trip(taptr::Json::parse(text));
  } catch (const taptr::JsonError&) {
    // a correct rejection
  } catch (const std::exception& e) {
    fuzz::die(std::string("Json::parse threw an exception other than JsonError: ") + e.what());
  }

  // JSON text -> ModelConfig, as load_model_file does with taptr.config.
  taptr::ModelConfig c;
  try {
    c = taptr::ModelConfig::from_json_text(text, kSource);
  } catch (const taptr::Error& e) {
    fuzz::check(std::strstr(e.what(), kSource) != nullptr,
                std::string("error message does not name the source: ") + e.what());
    return 0;
  } catch (const std::exception& e) {
    fuzz::die(std::string("ModelConfig::from_json_text threw an exception other than taptr::Error: ") + e.what());
  }

  // An accepted config is valid and round-trips through to_json.
  try {
    c.validate(kSource);
    const taptr::Json j = c.to_json();
    check_json_round_trip(j);
    const taptr::ModelConfig back = taptr::ModelConfig::from_json(taptr::Json::parse(j.dump()), kSource);
    fuzz::check(back.to_json() == j, "config changed in to_json -> from_json: " + j.dump());
  } catch (const std::exception& e) {
    fuzz::die(std::string("an accepted config fails its own checks: ") + e.what());
  }
  // The derived sizes the model builds from must be sane.
  for (int stage = 0; stage < 4; ++stage) fuzz::check(c.backbone_channels(stage) > 0, "non-positive channel count");
  fuzz::check(c.corr_samples_per_level() > 0, "non-positive correlation sample count");
  return 0;
}
