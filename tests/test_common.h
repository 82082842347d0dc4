// Helpers shared by the Check test programs.
#pragma once

#include <check.h>

#include <torch/torch.h>

#include <cstdlib>
#include <string>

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

// Runs a suite without forking (LibTorch thread pools do not survive fork).
inline int run_suite(Suite* s) {
  SRunner* sr = srunner_create(s);
  srunner_set_fork_status(sr, CK_NOFORK);
  srunner_run_all(sr, CK_NORMAL);
  int failed = srunner_ntests_failed(sr);
  srunner_free(sr);
  return failed == 0 ? EXIT_SUCCESS : EXIT_FAILURE;
}

}  // namespace taptr_test
