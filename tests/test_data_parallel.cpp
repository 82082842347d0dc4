// Data-parallel training through taptr-train (c10d, Gloo on loopback): two
// ranks with one clip each take the steps of one rank with two clips, a run
// resumes with two ranks or with another world size, and a lost rank, an
// unreachable rendezvous or mismatched options end every rank with a line
// that says so, leaving a checkpoint that resumes.
#include <torch/torch.h>

#include <arpa/inet.h>
#include <dirent.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include <check.h>

#include "taptr/io/config.h"
#include "taptr/io/json.h"
#include "taptr/io/safetensors.h"
#include "taptr/training/data_parallel.h"
#include "test_common.h"
#include "test_configs.h"

namespace {

std::string tool() {
  const char* t = std::getenv("TAPTR_TRAIN");
  return t ? t : "taptr-train";
}

// The test config of test_training.cpp, as a file taptr-train reads.
std::string write_config(const std::string& root) {
  const taptr::ModelConfig c = taptr_test::tiny_training_config();
  const std::string path = root + "/tiny.json";
  std::ofstream(path) << c.to_json().dump();
  return path;
}

// A run's common flags: tiny clips, the optional augmentations on (they
// draw from the per-clip generators too), an EMA that moves in few steps.
std::string run_flags(const std::string& config) {
  return "--config '" + config + "' --frames 8 --points 6 --seed 3 --ema-decay 0.5 --lr-drops 2 --validate-every 0 "
         "--val-clips 0 --threads 1 --paste-probability 0.5 --blur-probability 0.5 --panning-probability 0.5 "
         "--dist-timeout 60 ";
}

double max_difference(const std::string& a, const std::string& b) {
  auto ta = taptr::read_safetensors(a).tensors, tb = taptr::read_safetensors(b).tensors;
  ck_assert_int_eq(ta.size(), tb.size());
  double d = 0;
  for (const auto& kv : ta) {
    auto it = tb.find(kv.first);
    ck_assert_msg(it != tb.end(), "%s missing", kv.first.c_str());
    if (kv.second.is_floating_point())
      d = std::max(d, (kv.second.to(torch::kFloat64) - it->second.to(torch::kFloat64)).abs().max().item<double>());
    else
      ck_assert_msg(torch::equal(kv.second, it->second), "%s differs", kv.first.c_str());
  }
  return d;
}

int64_t checkpoint_step(const std::string& dir) {
  if (!taptr_test::exists(dir + "/trainer.json")) return -1;
  return taptr::Json::parse(taptr_test::slurp(dir + "/trainer.json")).at("step").as_int();
}

// A command started in the background, its output in files.
struct Background {
  pid_t pid = -1;
  std::string out, err;
};

// Process groups of the commands started, killed whatever a test's end.
std::vector<pid_t>& started_groups() {
  static std::vector<pid_t> groups;
  return groups;
}

void kill_started() {
  for (pid_t g : started_groups()) ::kill(-g, SIGKILL);
  for (pid_t g : started_groups()) ::waitpid(g, nullptr, WNOHANG);
  started_groups().clear();
}

// In a process group of its own (the launcher and its ranks), so that a
// failed test leaves nothing running (kill_started(), the teardown).
Background start(const std::string& cmd, const std::string& dir, const std::string& name) {
  Background b{-1, dir + "/" + name + ".out", dir + "/" + name + ".err"};
  b.pid = ::fork();
  if (b.pid == 0) {
    ::setpgid(0, 0);
    const std::string full = "exec " + cmd + " > '" + b.out + "' 2> '" + b.err + "'";
    ::execl("/bin/sh", "sh", "-c", full.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  ::setpgid(b.pid, b.pid);  // also here: no race with the child's own call
  started_groups().push_back(b.pid);
  return b;
}

// Exit status (-1: still running after `seconds`, then killed).
int wait_for(const Background& b, double seconds) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<int64_t>(1000 * seconds));
  int status = 0;
  while (std::chrono::steady_clock::now() < end) {
    if (::waitpid(b.pid, &status, WNOHANG) == b.pid) return WIFEXITED(status) ? WEXITSTATUS(status) : 128;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ::kill(-b.pid, SIGKILL);  // the launcher's ranks too
  ::waitpid(b.pid, &status, 0);
  return -1;
}

// A port the kernel had free a moment ago (bound to port 0, then closed).
int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  ck_assert(fd >= 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof a;
  ck_assert(::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0 &&
            ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0);
  ::close(fd);
  return ntohs(a.sin_port);
}

}  // namespace

START_TEST(test_two_ranks_equal_one_rank_accumulating) {
  torch::GradMode::set_enabled(true);
  const std::string root = taptr_test::scratch_dir("data-parallel-equivalence");
  const std::string flags = run_flags(write_config(root));
  // One rank, two clips a step; two ranks, one clip each.
  auto one = taptr_test::run_tool(tool(), "--out '" + root + "/one' --steps 3 --accumulate 2 " + flags, root);
  ck_assert_msg(one.status == 0, "one rank: status %d, stderr: %s", one.status, one.err.c_str());
  auto two = taptr_test::run_tool(tool(), "--out '" + root + "/two' --steps 3 --accumulate 1 --nproc 2 " + flags, root);
  ck_assert_msg(two.status == 0, "two ranks: status %d, stderr: %s", two.status, two.err.c_str());
  for (const char* f : {"model.safetensors", "ema.safetensors"}) {
    const double d = max_difference(root + "/one/" + f, root + "/two/" + f);
    ck_assert_msg(d < 1e-5, "%s: two ranks differ from one accumulating rank by %g", f, d);
  }
  // Training moved the weights, so the comparison says something: a third
  // run with one clip a step on one rank differs.
  auto half = taptr_test::run_tool(tool(), "--out '" + root + "/half' --steps 3 --accumulate 1 " + flags, root);
  ck_assert_msg(half.status == 0, "status %d, stderr: %s", half.status, half.err.c_str());
  const double apart = max_difference(root + "/one/model.safetensors", root + "/half/model.safetensors");
  ck_assert_msg(apart > 1e-4, "the clips of the second rank changed nothing (%g)", apart);
  // The last line says what ran; only rank 0 writes the log.
  const std::string last = two.out.substr(two.out.rfind("steps="));
  ck_assert_msg(last.rfind("steps=3 steps_per_s=", 0) == 0 && last.find(" world_size=2 threads=1\n") != std::string::npos,
                "last line: %s", last.c_str());
  ck_assert_int_eq(taptr_test::count_lines(taptr_test::slurp(root + "/two/train-log.csv")), 4);
  auto state = taptr::Json::parse(taptr_test::slurp(root + "/two/trainer.json"));
  ck_assert_int_eq(state.at("world_size").as_int(), 2);
  ck_assert_int_eq(state.at("step").as_int(), 3);
}
END_TEST

START_TEST(test_resume_with_two_ranks_and_with_another_world_size) {
  torch::GradMode::set_enabled(true);
  const std::string root = taptr_test::scratch_dir("data-parallel-resume");
  const std::string flags = run_flags(write_config(root)) + "--accumulate 1 --checkpoint-every 1000 ";
  auto straight = taptr_test::run_tool(tool(), "--out '" + root + "/straight' --steps 3 --nproc 2 " + flags, root);
  ck_assert_msg(straight.status == 0, "status %d, stderr: %s", straight.status, straight.err.c_str());
  // Two steps, then the third on resumption: the same weights.
  auto a = taptr_test::run_tool(tool(), "--out '" + root + "/resumed' --steps 2 --nproc 2 " + flags, root);
  ck_assert_msg(a.status == 0, "status %d, stderr: %s", a.status, a.err.c_str());
  ck_assert_int_eq(checkpoint_step(root + "/resumed"), 2);
  auto b = taptr_test::run_tool(tool(), "--out '" + root + "/resumed' --steps 3 --nproc 2 " + flags, root);
  ck_assert_msg(b.status == 0, "status %d, stderr: %s", b.status, b.err.c_str());
  for (const char* f : {"model.safetensors", "ema.safetensors"}) {
    const double d = max_difference(root + "/straight/" + f, root + "/resumed/" + f);
    ck_assert_msg(d < 1e-6, "%s: the resumed two-rank run differs by %g", f, d);
  }
  // A two-rank checkpoint continues on one rank (and says that the clips
  // of its steps change), and a one-rank checkpoint on two.
  const std::string flags2 = run_flags(write_config(root)) + "--checkpoint-every 1000 ";
  auto c = taptr_test::run_tool(tool(), "--out '" + root + "/w2' --steps 2 --accumulate 1 --nproc 2 " + flags2, root);
  ck_assert_msg(c.status == 0, "status %d, stderr: %s", c.status, c.err.c_str());
  auto d = taptr_test::run_tool(tool(), "--out '" + root + "/w2' --steps 3 " + flags2, root);
  ck_assert_msg(d.status == 0 && d.err.find("written by 2 ranks, this run has 1") != std::string::npos,
                "status %d, stderr: %s", d.status, d.err.c_str());
  ck_assert_int_eq(checkpoint_step(root + "/w2"), 3);
  ck_assert_int_eq(taptr::Json::parse(taptr_test::slurp(root + "/w2/trainer.json")).at("world_size").as_int(), 1);
  // And a one-rank checkpoint resumes on two ranks.
  auto e = taptr_test::run_tool(tool(), "--out '" + root + "/w2' --steps 4 --nproc 2 " + flags2, root);
  ck_assert_msg(e.status == 0 && e.err.find("written by 1 ranks, this run has 2") != std::string::npos,
                "status %d, stderr: %s", e.status, e.err.c_str());
  ck_assert_int_eq(checkpoint_step(root + "/w2"), 4);
}
END_TEST

// Rank 1 kills itself (SIGKILL) once step 3 is done, through the test hook
// TAPTR_TRAIN_TEST_KILL: rank 0 fails the exchange of step 4 at once (its
// Gloo peer's socket closes), names rank 1 as gone, saves the checkpoint of
// step 3, and the launcher reports rank 1's signal. Time limits come from
// --dist-timeout: rank 0 must stop before it would have timed out, and the
// launcher ends within its grace (dist-timeout + 10 s) after that.
START_TEST(test_a_killed_rank_stops_the_others) {
  torch::GradMode::set_enabled(true);
  const std::string root = taptr_test::scratch_dir("data-parallel-fault");
  const double dist_timeout = 20;
  const std::string flags = run_flags(write_config(root)) + "--dist-timeout " + std::to_string(static_cast<int>(dist_timeout)) + " ";
  const std::string cmd = "env TAPTR_TRAIN_TEST_KILL=1:3 " + tool() + " --out '" + root +
                          "/run' --steps 8 --accumulate 1 --checkpoint-every 1 --nproc 2 " + flags;
  const auto t0 = std::chrono::steady_clock::now();
  auto run = start(cmd, root, "run");
  const int status = wait_for(run, 2 * dist_timeout + 10 + 5 + 120);  // the steps, the grace, SIGKILL after SIGTERM
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const std::string err = taptr_test::slurp(run.err);
  ck_assert_msg(status == 128 + 9, "status %d after %g s, stderr: %s", status, took, err.c_str());
  ck_assert_msg(err.find("taptr-train: rank 1 of 2 was killed by signal 9") != std::string::npos &&
                    err.find("the other ranks stopped") != std::string::npos,
                "stderr: %s", err.c_str());
  ck_assert_msg(err.find("rank 0: the exchange of step 4 failed: rank 1 (pid ") != std::string::npos &&
                    err.find(") is gone; checkpoint of step 3 saved") != std::string::npos,
                "rank 0 does not name rank 1 at step 4: %s", err.c_str());
  // Rank 0 stopped on the lost peer, not on its timeout (the launcher did
  // not have to terminate it either: "the other ranks stopped").
  ck_assert_msg(err.find("imed out") == std::string::npos, "rank 0 waited for its timeout: %s", err.c_str());
  // The checkpoint on disk resumes.
  ck_assert_int_eq(checkpoint_step(root + "/run"), 3);
  auto again = taptr_test::run_tool(tool(), "--out '" + root + "/run' --steps 4 --accumulate 1 --checkpoint-every 1 --nproc 2 " + flags,
                                    root);
  ck_assert_msg(again.status == 0, "status %d, stderr: %s", again.status, again.err.c_str());
  ck_assert_int_eq(checkpoint_step(root + "/run"), 4);
}
END_TEST

START_TEST(test_bad_rendezvous_and_mismatched_options) {
  torch::GradMode::set_enabled(true);
  const std::string root = taptr_test::scratch_dir("data-parallel-errors");
  const std::string flags = run_flags(write_config(root)) + "--steps 1 ";
  // Rank 1 alone, rank 0 nowhere: it gives up after --dist-timeout.
  const std::string env1 = "RANK=1 WORLD_SIZE=2 MASTER_ADDR=127.0.0.1 MASTER_PORT=1 ";
  const auto t0 = std::chrono::steady_clock::now();
  auto lone = taptr_test::run_tool(env1 + tool(), "--out '" + root + "/lone' " + flags + "--dist-timeout 3", root);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ck_assert_msg(lone.status != 0 && taptr_test::count_lines(lone.err) == 1 &&
                    lone.err.find("rank 1 could not reach the rendezvous of rank 0 at 127.0.0.1:1 (MASTER_ADDR, "
                                  "MASTER_PORT)") != std::string::npos,
                "status %d, stderr: %s", lone.status, lone.err.c_str());
  ck_assert_msg(took < 30, "took %g s", took);
  // Malformed variables.
  auto bad = taptr_test::run_tool("RANK=2 WORLD_SIZE=2 " + tool(), "--out '" + root + "/bad' " + flags, root);
  ck_assert_msg(bad.status != 0 && bad.err.find("RANK=2 is not below WORLD_SIZE=2") != std::string::npos, "stderr: %s",
                bad.err.c_str());
  auto nan_port = taptr_test::run_tool("RANK=0 WORLD_SIZE=2 MASTER_PORT=http " + tool(), "--out '" + root + "/bad' " + flags,
                                       root);
  ck_assert_msg(nan_port.status != 0 && nan_port.err.find("MASTER_PORT=\"http\"") != std::string::npos, "stderr: %s",
                nan_port.err.c_str());
  auto both = taptr_test::run_tool("RANK=0 WORLD_SIZE=2 " + tool(), "--out '" + root + "/bad' --nproc 2 " + flags, root);
  ck_assert_msg(both.status != 0 && both.err.find("unset RANK and WORLD_SIZE") != std::string::npos, "stderr: %s",
                both.err.c_str());
  ck_assert(!taptr_test::exists(root + "/bad"));
  // Two ranks started by hand with different clip lengths.
  const std::string port = "MASTER_PORT=" + std::to_string(free_port()) + " MASTER_ADDR=127.0.0.1 WORLD_SIZE=2 ";
  auto r0 = start("env RANK=0 " + port + tool() + " --out '" + root + "/mixed' " + flags, root, "r0");
  auto r1 = start("env RANK=1 " + port + tool() + " --out '" + root + "/mixed' " + flags + "--frames 9", root, "r1");
  const int s0 = wait_for(r0, 60), s1 = wait_for(r1, 60);
  const std::string e0 = taptr_test::slurp(r0.err), e1 = taptr_test::slurp(r1.err);
  for (const auto* e : {&e0, &e1})
    ck_assert_msg(e->find("rank 1's training options differ from rank 0's: frames is 9 there, 8 on rank 0") !=
                      std::string::npos,
                  "stderr: %s", e->c_str());
  ck_assert_msg(s0 > 0 && s1 > 0, "status %d and %d", s0, s1);
  ck_assert(checkpoint_step(root + "/mixed") < 0);
}
END_TEST

START_TEST(test_checksum_sees_bytes_and_shapes) {
  auto a = torch::arange(6, torch::kFloat32);
  auto b = a.clone();
  ck_assert(taptr::tensor_checksum({a}) == taptr::tensor_checksum({b}));
  b[3] = std::nextafter(3.0f, 4.0f);
  ck_assert(taptr::tensor_checksum({a}) != taptr::tensor_checksum({b}));
  ck_assert(taptr::tensor_checksum({a}) != taptr::tensor_checksum({a.view({2, 3})}));
  ck_assert(taptr::tensor_checksum({a.narrow(0, 0, 3), a.narrow(0, 3, 3)}) !=
            taptr::tensor_checksum({a.narrow(0, 3, 3), a.narrow(0, 0, 3)}));
}
END_TEST

int main() {
  Suite* s = suite_create("data-parallel");
  TCase* tc = tcase_create("core");
  tcase_set_timeout(tc, 600);
  tcase_add_checked_fixture(tc, nullptr, kill_started);
  tcase_add_test(tc, test_checksum_sees_bytes_and_shapes);
  if (taptr::data_parallel_available()) {
    tcase_add_test(tc, test_two_ranks_equal_one_rank_accumulating);
    tcase_add_test(tc, test_resume_with_two_ranks_and_with_another_world_size);
    tcase_add_test(tc, test_bad_rendezvous_and_mismatched_options);
  } else {
    taptr_test::skip("test_data_parallel: this LibTorch has no Gloo (c10d ProcessGroupGloo): only the checksum "
                     "test ran, not the four data-parallel runs");
  }
  suite_add_tcase(s, tc);
  if (taptr::data_parallel_available()) {
    // A case of its own, to run alone (CK_RUN_CASE=killed-rank) for the
    // repeated runs of docs/hardening.md.
    TCase* killed = tcase_create("killed-rank");
    tcase_set_timeout(killed, 600);
    tcase_add_checked_fixture(killed, nullptr, kill_started);
    tcase_add_test(killed, test_a_killed_rank_stops_the_others);
    suite_add_tcase(s, killed);
  }
  return taptr_test::run_suite(s);
}
