// Helpers shared by the Check test programs.
#pragma once

#include <check.h>

#include <torch/torch.h>

#include <sys/stat.h>
#include <sys/wait.h>

#include <cstdlib>
#include <fstream>
#include <sstream>
#include <cstdio>
#include <string>
#include <vector>

namespace taptr_test {

// Directory of the reference fixtures (tests/data/official-v1), set by meson.
inline std::string data_dir() {
  const char* d = std::getenv("TAPTR_TEST_DATA");
  return d ? d : TAPTR_TEST_DATA_DEFAULT;
}

inline std::string fixture(const std::string& name) { return data_dir() + "/official-v1/" + name; }

// A fresh scratch directory under the build tree.
inline std::string scratch_dir(const std::string& name) {
  const char* b = std::getenv("TAPTR_TEST_SCRATCH");
  std::string dir = std::string(b ? b : "/tmp") + "/" + name;
  std::string cmd = "rm -rf '" + dir + "' && mkdir -p '" + dir + "'";
  if (std::system(cmd.c_str()) != 0) ck_abort_msg("cannot create %s", dir.c_str());
  return dir;
}

inline std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

inline bool exists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

inline int count_lines(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

// Ground-truth positions [N, T, 2] that differ per point and frame:
// x = 10 + 7n + t, y = 20 + 3n + 2t (for the metric tests).
inline torch::Tensor gt_positions(int64_t N, int64_t T) {
  auto t = torch::empty({N, T, 2}, torch::kFloat32);
  for (int64_t n = 0; n < N; ++n)
    for (int64_t f = 0; f < T; ++f) {
      t[n][f][0] = static_cast<float>(10 + 7 * n + f);
      t[n][f][1] = static_cast<float>(20 + 3 * n + 2 * f);
    }
  return t;
}

// A command-line tool run: exit status, stdout, stderr.
struct ToolRun {
  int status;
  std::string out, err;
};

// Runs `tool args` through the shell, its output captured in files of `dir`.
inline ToolRun run_tool(const std::string& tool, const std::string& args, const std::string& dir) {
  const std::string out_file = dir + "/stdout.txt", err_file = dir + "/stderr.txt";
  const std::string cmd = tool + " " + args + " > '" + out_file + "' 2> '" + err_file + "'";
  const int rc = std::system(cmd.c_str());
  return {WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, slurp(out_file), slurp(err_file)};
}

// Without fork, a failed assertion leaves its test by longjmp, past the
// destructors of its guards: restoring LibTorch's grad mode before every test
// keeps one failure from turning the tests after it into aborts.
inline void restore_grad_mode() { torch::GradMode::set_enabled(true); }

// Runs a suite without forking (LibTorch thread pools do not survive fork).
// A check that cannot run here says why; run_suite() then exits with 77,
// which meson reports as SKIP (the reasons are printed), unless a test failed.
inline std::vector<std::string>& skipped_checks() {
  static std::vector<std::string> reasons;
  return reasons;
}
inline void skip(const std::string& reason) {
  std::fprintf(stderr, "SKIP: %s\n", reason.c_str());
  skipped_checks().push_back(reason);
}

inline int run_suite(Suite* s) {
  SRunner* sr = srunner_create(s);
  srunner_set_fork_status(sr, CK_NOFORK);
  srunner_run_all(sr, CK_NORMAL);
  int failed = srunner_ntests_failed(sr);
  srunner_free(sr);
  if (failed != 0) return EXIT_FAILURE;
  if (!skipped_checks().empty()) {
    for (const std::string& r : skipped_checks()) std::printf("SKIP: %s\n", r.c_str());
    return 77;
  }
  return EXIT_SUCCESS;
}

}  // namespace taptr_test
