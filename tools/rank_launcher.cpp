#include "rank_launcher.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <thread>

namespace taptr_cli {

namespace {

pid_t g_children[256];
int g_count = 0;

void forward_signal(int sig) {
  for (int i = 0; i < g_count; ++i)
    if (g_children[i] > 0) ::kill(g_children[i], sig);
}

// A port the kernel had free a moment ago (the rendezvous binds it next).
int free_local_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) throw std::runtime_error("cannot open a socket to find a free port");
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  socklen_t len = sizeof a;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) != 0) {
    ::close(fd);
    throw std::runtime_error("cannot find a free local port for the rendezvous (set MASTER_PORT)");
  }
  ::close(fd);
  return ntohs(a.sin_port);
}

std::string describe_status(int status) {
  if (WIFSIGNALED(status)) {
    const int sig = WTERMSIG(status);
    const char* name = ::strsignal(sig);
    return "was killed by signal " + std::to_string(sig) + (name ? std::string(" (") + name + ")" : "");
  }
  return "exited with status " + std::to_string(WEXITSTATUS(status));
}

}  // namespace

int run_local_ranks(int nproc, const std::vector<std::string>& args, double grace_seconds, const char* program) {
  if (nproc < 1 || nproc > 256) throw std::runtime_error("--nproc must be in [1, 256]");
  const char* port_env = std::getenv("MASTER_PORT");
  const std::string port = port_env != nullptr && *port_env ? port_env : std::to_string(free_local_port());
  const char* addr_env = std::getenv("MASTER_ADDR");
  const std::string addr = addr_env != nullptr && *addr_env ? addr_env : "127.0.0.1";
  std::fflush(nullptr);
  g_count = nproc;
  for (int r = 0; r < nproc; ++r) {
    const pid_t pid = ::fork();
    if (pid < 0) {
      forward_signal(SIGTERM);
      throw std::runtime_error("cannot start rank " + std::to_string(r) + ": fork failed");
    }
    if (pid == 0) {
      ::setenv("RANK", std::to_string(r).c_str(), 1);
      ::setenv("LOCAL_RANK", std::to_string(r).c_str(), 1);
      ::setenv("WORLD_SIZE", std::to_string(nproc).c_str(), 1);
      ::setenv("MASTER_ADDR", addr.c_str(), 1);
      ::setenv("MASTER_PORT", port.c_str(), 1);
      std::vector<char*> argv;
      for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
      argv.push_back(nullptr);
      ::execv("/proc/self/exe", argv.data());
      std::fprintf(stderr, "%s: rank %d: cannot run %s: %s\n", program, r, args[0].c_str(), std::strerror(errno));
      ::_exit(127);
    }
    g_children[r] = pid;
  }
  struct sigaction sa{};
  sa.sa_handler = forward_signal;
  ::sigaction(SIGINT, &sa, nullptr);
  ::sigaction(SIGTERM, &sa, nullptr);

  int running = nproc, failed_rank = -1, failed_status = 0;
  std::chrono::steady_clock::time_point deadline{};
  bool terminated = false;
  while (running > 0) {
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, WNOHANG);
    if (pid > 0) {
      for (int r = 0; r < nproc; ++r) {
        if (g_children[r] != pid) continue;
        g_children[r] = -1;
        --running;
        const bool ok = WIFEXITED(status) && WEXITSTATUS(status) == 0;
        if (!ok && failed_rank < 0) {
          failed_rank = r;
          failed_status = status;
          deadline = std::chrono::steady_clock::now() +
                     std::chrono::milliseconds(static_cast<int64_t>(1000 * grace_seconds));
        }
      }
      continue;
    }
    if (pid < 0 && errno != EINTR) break;
    if (failed_rank >= 0 && std::chrono::steady_clock::now() > deadline) {
      forward_signal(terminated ? SIGKILL : SIGTERM);
      terminated = true;
      deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  g_count = 0;
  if (failed_rank < 0) return 0;
  std::fprintf(stderr, "%s: rank %d of %d %s; %s\n", program, failed_rank, nproc, describe_status(failed_status).c_str(),
               terminated ? "the other ranks were terminated" : "the other ranks stopped");
  return WIFSIGNALED(failed_status) ? 128 + WTERMSIG(failed_status) : WEXITSTATUS(failed_status);
}

}  // namespace taptr_cli
