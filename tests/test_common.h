// Helpers shared by the Check test programs.
#pragma once

#include <check.h>

#include <torch/torch.h>

#include <dirent.h>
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

// Names in a directory other than . and .. (none when it cannot be read).
inline std::vector<std::string> entries(const std::string& dir) {
  std::vector<std::string> v;
  if (DIR* d = ::opendir(dir.c_str())) {
    while (dirent* e = ::readdir(d)) {
      std::string n = e->d_name;
      if (n != "." && n != "..") v.push_back(n);
    }
    ::closedir(d);
  }
  return v;
}

inline bool exists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

// Equal shapes, dtypes and values.
inline bool same(const torch::Tensor& a, const torch::Tensor& b) {
  return a.sizes() == b.sizes() && a.scalar_type() == b.scalar_type() && torch::equal(a, b);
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

// The tests of a program, in the order they are defined: TAPTR_TEST defines
// a Check test and registers it, so that no test is defined and never run.
struct RegisteredTest {
  std::string case_name;  // "" for the program's first case
  const TTest* test;
};
inline std::vector<RegisteredTest>& registered_tests() {
  static std::vector<RegisteredTest> tests;
  return tests;
}
inline bool register_test(const char* case_name, const TTest* test) {
  registered_tests().push_back({case_name, test});
  return true;
}

// One test case of a suite: its name, its timeout in seconds (0 keeps Check's
// default), whether LibTorch's grad mode is restored before each test, its
// Check tags (CK_INCLUDE_TAGS), if any, and tests added besides the registered
// ones of the case.
struct Case {
  const char* name;
  int timeout_s;
  bool restores_grad_mode;
  const char* tags = nullptr;
  std::vector<const TTest*> tests = {};
};

// Builds the suite from its cases (each with its registered tests, in the
// order of definition) and runs it as run_suite() does.
inline int run_cases(const char* suite_name, const std::vector<Case>& cases) {
  Suite* s = suite_create(suite_name);
  size_t assigned = 0;
  for (size_t i = 0; i < cases.size(); ++i) {
    const Case& c = cases[i];
    TCase* tc = tcase_create(c.name);
    if (c.restores_grad_mode) tcase_add_checked_fixture(tc, restore_grad_mode, nullptr);
    if (c.timeout_s > 0) tcase_set_timeout(tc, c.timeout_s);
    if (c.tags) tcase_set_tags(tc, c.tags);
    for (const TTest* t : c.tests) tcase_add_test(tc, t);
    for (const RegisteredTest& r : registered_tests())
      if (r.case_name == c.name || (i == 0 && r.case_name.empty())) {
        tcase_add_test(tc, r.test);
        ++assigned;
      }
    suite_add_tcase(s, tc);
  }
  if (assigned != registered_tests().size()) {
    std::fprintf(stderr, "%s: a test names a case the suite does not have\n", suite_name);
    return EXIT_FAILURE;
  }
  return run_suite(s);
}

}  // namespace taptr_test

// A Check test of the program's first case (TAPTR_TEST) or of a named case
// (TAPTR_TEST_IN), registered for taptr_test::run_cases(); ends with END_TEST.
#define TAPTR_TEST_IN(case_name, test_name)                                               \
  static void test_name##_fn(int _i CK_ATTRIBUTE_UNUSED);                                 \
  static const TTest test_name##_ttest = {#test_name, test_name##_fn, __FILE__, __LINE__}; \
  [[maybe_unused]] static const bool test_name##_registered =                             \
      taptr_test::register_test(case_name, &test_name##_ttest);                          \
  static void test_name##_fn(int _i CK_ATTRIBUTE_UNUSED)
#define TAPTR_TEST(test_name) TAPTR_TEST_IN("", test_name)
