// libFuzzer harness of taptr::read_safetensors (model files and TAP clips
// are safetensors files). The input bytes are the file.
//
// A taptr::Error naming the file is a correct rejection; any other
// exception, a crash, a sanitizer report, a hang or an allocation beyond
// libFuzzer's -rss_limit_mb is a bug. A file that reads must survive a round
// trip through write_safetensors with the same tensors and metadata.
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <exception>
#include <string>

#include "fuzz_common.h"
#include "taptr/io/safetensors.h"
#include "taptr/runtime/error.h"

namespace {

bool same_bytes(const torch::Tensor& a, const torch::Tensor& b) {
  if (a.scalar_type() != b.scalar_type() || a.sizes() != b.sizes()) return false;
  const size_t n = static_cast<size_t>(a.numel()) * a.element_size();
  return n == 0 || std::memcmp(a.data_ptr(), b.data_ptr(), n) == 0;
}

void check_file(const taptr::SafetensorsFile& f, const std::string& what) {
  for (const auto& kv : f.tensors) {
    const torch::Tensor& t = kv.second;
    fuzz::check(t.defined() && t.device().is_cpu() && t.is_contiguous(),
                what + ": tensor \"" + kv.first + "\" is not a defined contiguous CPU tensor");
    fuzz::check(kv.first != "__metadata__", what + ": a tensor is named __metadata__");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static fuzz::InputFile input;
  static const std::string copy = fuzz::scratch_path("fuzz_safetensors.out");
  const std::string& path = input.write(data, size);

  taptr::SafetensorsFile f;
  try {
    f = taptr::read_safetensors(path);
  } catch (const taptr::Error& e) {
    fuzz::check(std::strstr(e.what(), path.c_str()) != nullptr,
                std::string("error message does not name the file: ") + e.what());
    return 0;
  } catch (const std::exception& e) {
    fuzz::die(std::string("read_safetensors threw an exception other than taptr::Error: ") + e.what());
  }
  check_file(f, "read");

  // Round trip: what was read is written and read back unchanged.
  try {
    taptr::write_safetensors(copy, f.tensors, f.metadata);
  } catch (const std::exception& e) {
    fuzz::die(std::string("write_safetensors refused what read_safetensors accepted: ") + e.what());
  }
  taptr::SafetensorsFile back;
  try {
    back = taptr::read_safetensors(copy);
  } catch (const std::exception& e) {
    fuzz::die(std::string("read_safetensors refused what write_safetensors wrote: ") + e.what());
  }
  std::remove(copy.c_str());
  check_file(back, "round trip");
  fuzz::check(back.metadata == f.metadata, "metadata changed in the round trip");
  fuzz::check(back.tensors.size() == f.tensors.size(), "tensor count changed in the round trip");
  for (const auto& kv : f.tensors) {
    auto it = back.tensors.find(kv.first);
    fuzz::check(it != back.tensors.end(), "tensor \"" + kv.first + "\" lost in the round trip");
    fuzz::check(same_bytes(kv.second, it->second), "tensor \"" + kv.first + "\" changed in the round trip");
  }
  return 0;
}
