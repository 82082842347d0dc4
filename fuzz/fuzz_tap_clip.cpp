// libFuzzer harness of taptr::read_tap_clip: a safetensors file that must
// hold "video" uint8 [T, H, W, 3] and "queries" float32 [N, 3] inside the
// clip. The input bytes are the file.
//
// A taptr::Error naming the file is a correct rejection; any other
// exception, a crash, a sanitizer report, a hang or runaway memory is a
// bug, and so is an accepted clip that breaks the documented guarantees.
#include <cmath>
#include <cstdint>
#include <cstring>
#include <exception>
#include <string>

#include "fuzz_common.h"
#include "taptr/io/tap_clip.h"
#include "taptr/runtime/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static fuzz::InputFile input;
  const std::string& path = input.write(data, size);

  taptr::TapClip clip;
  try {
    clip = taptr::read_tap_clip(path);
  } catch (const taptr::Error& e) {
    fuzz::check(std::strstr(e.what(), path.c_str()) != nullptr,
                std::string("error message does not name the file: ") + e.what());
    return 0;
  } catch (const std::exception& e) {
    fuzz::die(std::string("read_tap_clip threw an exception other than taptr::Error: ") + e.what());
  }

  // What read_tap_clip promises to its callers (taptr-track, taptr-eval).
  const torch::Tensor& v = clip.video;
  fuzz::check(v.defined() && v.scalar_type() == torch::kUInt8 && v.dim() == 4 && v.size(3) == 3,
              "accepted video is not uint8 [T, H, W, 3]");
  const int64_t T = v.size(0), H = v.size(1), W = v.size(2);
  fuzz::check(T >= 1 && H >= 2 && W >= 2, "accepted video is empty or smaller than 2x2");
  const torch::Tensor& q = clip.queries;
  fuzz::check(q.defined() && q.scalar_type() == torch::kFloat32 && q.dim() == 2 && q.size(1) == 3 && q.size(0) >= 1,
              "accepted queries are not float32 [N, 3] with N >= 1");
  const torch::Tensor qc = q.contiguous();
  auto a = qc.accessor<float, 2>();
  for (int64_t n = 0; n < q.size(0); ++n) {
    const float t = a[n][0], x = a[n][1], y = a[n][2];
    fuzz::check(std::isfinite(t) && std::isfinite(x) && std::isfinite(y), "accepted query is not finite");
    fuzz::check(t == std::floor(t) && t >= 0 && t < T, "accepted query frame outside the clip");
    fuzz::check(x >= 0 && x <= W - 1 && y >= 0 && y <= H - 1, "accepted query outside the frame");
  }
  fuzz::check(!clip.extra.count("video") && !clip.extra.count("queries"), "video or queries repeated in extra");
  // The first and last pixel can be read (the storage really is T*H*W*3 bytes).
  if (v.numel() > 0) {
    auto flat = v.contiguous().view(-1);
    volatile uint8_t first = flat[0].item<uint8_t>(), last = flat[flat.numel() - 1].item<uint8_t>();
    (void)first;
    (void)last;
  }
  return 0;
}
