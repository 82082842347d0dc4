// Small helpers shared by the command-line tools.
#pragma once

#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <string>
#include <thread>

#include <torch/torch.h>

#include "taptr/runtime/allocator.h"
#include "taptr/runtime/cpu_kernels.h"
#include "taptr/runtime/error.h"
#include "taptr/runtime/threads.h"

namespace taptr_cli {

// A one-line message of any exception (LibTorch messages span lines).
inline std::string one_line(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '\n' || c == '\r') {
      if (!out.empty() && out.back() != ' ') out += ' ';
      if (out.size() > 400) break;
      continue;
    }
    out += c;
  }
  while (!out.empty() && out.back() == ' ') out.pop_back();
  return out;
}

// The value after flag argv[i] (advancing i); throws when it is missing.
inline std::string flag_value(int argc, char** argv, int& i) {
  const std::string flag = argv[i];
  if (i + 1 >= argc) throw taptr::Error(flag + " needs a value (see --help)");
  return argv[++i];
}

// Takes the value of the flag being handled (see parse_flags).
using FlagValue = std::function<std::string()>;

// Walks the command line: --help or -h prints `usage` and exits with 0; every
// other argument goes to handle(flag, value), which returns false for a flag
// it does not know (an error naming it).
template <class Handle>
void parse_flags(int argc, char** argv, const char* usage, Handle handle) {
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    if (flag == "--help" || flag == "-h") {
      std::fputs(usage, stdout);
      std::exit(0);
    }
    const FlagValue value = [&] { return flag_value(argc, argv, i); };
    if (!handle(flag, value)) throw taptr::Error("unknown option \"" + flag + "\" (see --help)");
  }
}

inline int64_t parse_int(const std::string& flag, const std::string& v, int64_t lo, int64_t hi) {
  size_t used = 0;
  long long x = 0;
  try {
    x = std::stoll(v, &used);
  } catch (...) {
    used = 0;
  }
  if (used != v.size() || v.empty() || x < lo || x > hi)
    throw taptr::Error(flag + " expects an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got \"" + v + "\"");
  return x;
}

// A finite number in [lo, hi].
inline double parse_number(const std::string& flag, const std::string& v, double lo, double hi) {
  size_t used = 0;
  double x = 0;
  try {
    x = std::stod(v, &used);
  } catch (...) {
    used = 0;
  }
  if (v.empty() || used != v.size() || !std::isfinite(x) || x < lo || x > hi) {
    char range[64];
    std::snprintf(range, sizeof range, "[%g, %g]", lo, hi);
    throw taptr::Error(flag + " expects a number in " + range + ", got \"" + v + "\"");
  }
  return x;
}

struct FrameSize {
  int64_t height = 0, width = 0;
};

// "HxW", or with square_ok also "S" (S x S), each side in [lo, hi];
// `expects` describes the accepted forms in the error message.
inline FrameSize parse_size(const std::string& flag, const std::string& v, int64_t lo, int64_t hi, bool square_ok,
                            const std::string& expects = "HxW") {
  const size_t x = v.find('x');
  if (x == std::string::npos) {
    if (!square_ok) throw taptr::Error(flag + " expects " + expects + ", got \"" + v + "\"");
    const int64_t s = parse_int(flag, v, lo, hi);
    return {s, s};
  }
  return {parse_int(flag, v.substr(0, x), lo, hi), parse_int(flag, v.substr(x + 1), lo, hi)};
}

// Threads for LibTorch: explicit, since it may start with only one.
// Also asks for LibTorch's AVX-512 kernels where the CPU has them (see
// taptr/runtime/cpu_kernels.h; before any tensor work) and lets malloc reuse large
// freed blocks (see taptr/runtime/allocator.h).
inline void set_threads(int64_t n) {
  taptr::prefer_avx512_kernels();
  taptr::set_cpu_threads(static_cast<int>(n));
  taptr::reuse_large_allocations();
}

// Peak resident set size of this process in MB (VmHWM), or -1.
inline double peak_rss_mb() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  return -1;
}

}  // namespace taptr_cli
