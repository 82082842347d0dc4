#include "taptr/training/data_parallel.h"

#include <cerrno>
#include <climits>
#include <cstdlib>
#include <cstring>
#include <map>
#include <chrono>
#include <thread>

#include "taptr/runtime/error.h"

#include <c10/util/Logging.h>
#include <signal.h>
#include <unistd.h>

#ifdef TAPTR_HAVE_GLOO
#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#ifdef TAPTR_HAVE_NCCL
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif
#endif

namespace taptr {

namespace {

int env_int(const char* name, int fallback, int lo, int hi) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') return fallback;
  char* end = nullptr;
  errno = 0;
  const long x = std::strtol(v, &end, 10);
  if (errno != 0 || *end != '\0' || x < lo || x > hi)
    throw Error(std::string("the environment variable ") + name + "=\"" + v + "\" is not an integer in [" +
                std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return static_cast<int>(x);
}

std::string to_text(const std::vector<uint8_t>& v) { return std::string(v.begin(), v.end()); }
std::vector<uint8_t> to_bytes(const std::string& s) { return std::vector<uint8_t>(s.begin(), s.end()); }

// c10d logs its retries and timeouts on its own (through glog in Debian's
// LibTorch); the errors that end a run say the same in one line.
void quiet_library_logging() {
#if defined(C10_USE_GLOG) && defined(TAPTR_HAVE_GLOG)
  FLAGS_minloglevel = 3;
#elif !defined(C10_USE_GLOG)
  FLAGS_caffe2_log_level = 3;
#endif
}

std::string host_name() {
  char buf[256] = "";
  ::gethostname(buf, sizeof buf - 1);
  return buf;
}

// Gone, or dead and not yet reaped by its parent.
bool process_gone(pid_t pid) {
  if (::kill(pid, 0) != 0) return errno == ESRCH;
  std::FILE* f = std::fopen(("/proc/" + std::to_string(pid) + "/stat").c_str(), "r");
  if (f == nullptr) return false;
  char state = '?';
  const int n = std::fscanf(f, "%*d (%*[^)]) %c", &state);
  std::fclose(f);
  return n == 1 && (state == 'Z' || state == 'X');
}

bool is_loopback(const std::string& addr) {
  return addr == "localhost" || addr == "::1" || addr.rfind("127.", 0) == 0;
}

}  // namespace

DistributedEnvironment DistributedEnvironment::from_environment() {
  DistributedEnvironment e;
  e.world_size = env_int("WORLD_SIZE", 1, 1, 65536);
  e.rank = env_int("RANK", 0, 0, 65535);
  e.local_rank = env_int("LOCAL_RANK", e.rank, 0, 65535);
  if (const char* a = std::getenv("MASTER_ADDR"); a != nullptr && *a != '\0') e.master_addr = a;
  e.master_port = env_int("MASTER_PORT", 29500, 1, 65535);
  if (e.rank >= e.world_size)
    throw Error("RANK=" + std::to_string(e.rank) + " is not below WORLD_SIZE=" + std::to_string(e.world_size));
  if (e.world_size > 1 && std::getenv("RANK") == nullptr) throw Error("WORLD_SIZE is set but RANK is not");
  return e;
}

uint64_t tensor_checksum(const std::vector<torch::Tensor>& tensors) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (const auto& t : tensors) {
    auto c = t.detach().to(torch::kCPU).contiguous();
    const auto* p = static_cast<const unsigned char*>(c.data_ptr());
    const size_t n = static_cast<size_t>(c.numel()) * c.element_size();
    for (size_t i = 0; i < n; ++i) {
      h ^= p[i];
      h *= 0x100000001b3ull;
    }
    for (auto d : c.sizes()) {  // the shapes count too
      h ^= static_cast<uint64_t>(d);
      h *= 0x100000001b3ull;
    }
  }
  return h;
}

#ifdef TAPTR_HAVE_GLOO

bool data_parallel_available() { return true; }

struct DataParallelGroup::Impl {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> gloo;
#ifdef TAPTR_HAVE_NCCL
  c10::intrusive_ptr<c10d::ProcessGroupNCCL> nccl;
#endif
  int64_t uses = 0;  // makes the store keys of each use distinct

  std::string key(const std::string& what) { return what + "#" + std::to_string(uses++); }
};

DataParallelGroup::DataParallelGroup(const DistributedEnvironment& env, torch::Device device,
                                     std::chrono::milliseconds timeout)
    : env_(env), impl_(std::make_unique<Impl>()) {
  quiet_library_logging();
  const std::string where = env.master_addr + ":" + std::to_string(env.master_port);
  const double seconds = static_cast<double>(timeout.count()) / 1000.0;
  char secs[32];
  std::snprintf(secs, sizeof secs, "%g", seconds);
  try {
    c10d::TCPStoreOptions so;
    so.port = static_cast<std::uint16_t>(env.master_port);
    so.isServer = env.rank == 0;
    so.numWorkers = static_cast<std::size_t>(env.world_size);
    so.waitWorkers = true;
    so.timeout = timeout;
    impl_->store = c10::make_intrusive<c10d::TCPStore>(env.master_addr, so);
  } catch (const std::exception& e) {
    if (env.rank == 0)
      throw Error("rank 0 could not host the rendezvous on " + where + " (MASTER_ADDR, MASTER_PORT), or not all " +
                  std::to_string(env.world_size) + " ranks joined within " + secs + " s: " + e.what());
    throw Error("rank " + std::to_string(env.rank) + " could not reach the rendezvous of rank 0 at " + where +
                " (MASTER_ADDR, MASTER_PORT) within " + secs + " s: " + e.what());
  }
  try {
    auto opts = c10d::ProcessGroupGloo::Options::create(timeout);
    if (const char* ifname = std::getenv("GLOO_SOCKET_IFNAME"); ifname != nullptr && *ifname != '\0')
      opts->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
    else if (is_loopback(env.master_addr))
      opts->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
    else
      opts->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    opts->threads = 2;
    impl_->gloo = c10::make_intrusive<c10d::ProcessGroupGloo>(
        c10::make_intrusive<c10d::PrefixStore>("gloo", impl_->store), env.rank, env.world_size, opts);
#ifdef TAPTR_HAVE_NCCL
    if (device.is_cuda()) {
      auto nopts = c10d::ProcessGroupNCCL::Options::create();
      nopts->timeout = timeout;
      impl_->nccl = c10::make_intrusive<c10d::ProcessGroupNCCL>(
          c10::make_intrusive<c10d::PrefixStore>("nccl", impl_->store), env.rank, env.world_size, nopts);
    }
#endif
    // Who is where, to name a rank that disappears.
    impl_->store->set("rank/" + std::to_string(env.rank),
                      to_bytes(host_name() + " " + std::to_string(static_cast<long>(::getpid()))));
  } catch (const std::exception& e) {
    throw Error("rank " + std::to_string(env.rank) + ": the process group of " + std::to_string(env.world_size) +
                " ranks failed to connect: " + e.what());
  }
}

DataParallelGroup::~DataParallelGroup() = default;

namespace {

// Runs a collective on flat tensors; CUDA tensors go through the CPU when
// there is no NCCL group.
template <typename Launch>
void run_collective(c10d::ProcessGroupGloo& gloo, std::vector<torch::Tensor>& flat, Launch launch) {
  std::vector<torch::Tensor> staged;
  for (auto& t : flat) staged.push_back(t.is_cuda() ? t.to(torch::kCPU) : t);
  std::vector<c10::intrusive_ptr<c10d::Work>> works;
  for (auto& t : staged) {
    std::vector<at::Tensor> one{t};
    works.push_back(launch(gloo, one));
  }
  for (auto& w : works) w->wait();
  for (size_t i = 0; i < flat.size(); ++i)
    if (flat[i].is_cuda()) flat[i].copy_(staged[i]);
}

}  // namespace

void DataParallelGroup::allreduce_sum(torch::Tensor& t) {
  std::vector<torch::Tensor> v{t.contiguous()};
#ifdef TAPTR_HAVE_NCCL
  if (impl_->nccl && t.is_cuda()) {
    impl_->nccl->allreduce(v)->wait();
    if (!t.is_same(v[0])) t.copy_(v[0]);
    return;
  }
#endif
  run_collective(*impl_->gloo, v, [](c10d::ProcessGroupGloo& g, std::vector<at::Tensor>& one) {
    return g.allreduce(one);
  });
  if (!t.is_same(v[0])) t.copy_(v[0]);
}

namespace {

struct Bucket {
  std::vector<size_t> members;
  torch::Tensor flat;
};

std::vector<Bucket> make_buckets(const std::vector<torch::Tensor>& tensors, int64_t bucket_bytes) {
  std::vector<Bucket> buckets;
  int64_t bytes = 0;
  for (size_t i = 0; i < tensors.size(); ++i) {
    const auto& t = tensors[i];
    const bool fits = !buckets.empty() && bytes + t.numel() * t.element_size() <= bucket_bytes &&
                      tensors[buckets.back().members[0]].scalar_type() == t.scalar_type() &&
                      tensors[buckets.back().members[0]].device() == t.device();
    if (!fits) {
      buckets.emplace_back();
      bytes = 0;
    }
    buckets.back().members.push_back(i);
    bytes += t.numel() * t.element_size();
  }
  for (auto& b : buckets) {
    std::vector<torch::Tensor> parts;
    for (auto i : b.members) parts.push_back(tensors[i].reshape(-1));
    b.flat = torch::cat(parts);
  }
  return buckets;
}

void scatter_back(const Bucket& b, std::vector<torch::Tensor>& tensors) {
  int64_t offset = 0;
  for (auto i : b.members) {
    auto& t = tensors[i];
    t.copy_(b.flat.narrow(0, offset, t.numel()).view_as(t));
    offset += t.numel();
  }
}

}  // namespace

void DataParallelGroup::allreduce_mean(std::vector<torch::Tensor>& tensors, int64_t bucket_bytes) {
  torch::NoGradGuard no_grad;
  auto buckets = make_buckets(tensors, bucket_bytes);
  std::vector<torch::Tensor> flat;
  for (auto& b : buckets) flat.push_back(b.flat);
#ifdef TAPTR_HAVE_NCCL
  if (impl_->nccl && !flat.empty() && flat[0].is_cuda()) {
    std::vector<c10::intrusive_ptr<c10d::Work>> works;
    for (auto& f : flat) {
      std::vector<at::Tensor> one{f};
      works.push_back(impl_->nccl->allreduce(one));
    }
    for (auto& w : works) w->wait();
  } else
#endif
  {
    run_collective(*impl_->gloo, flat, [](c10d::ProcessGroupGloo& g, std::vector<at::Tensor>& one) {
      return g.allreduce(one);
    });
  }
  for (size_t i = 0; i < buckets.size(); ++i) {
    buckets[i].flat = flat[i].div_(static_cast<double>(env_.world_size));
    scatter_back(buckets[i], tensors);
  }
}

void DataParallelGroup::broadcast(std::vector<torch::Tensor>& tensors) {
  torch::NoGradGuard no_grad;
  auto buckets = make_buckets(tensors, 16 << 20);
  std::vector<torch::Tensor> flat;
  for (auto& b : buckets) flat.push_back(b.flat);
  run_collective(*impl_->gloo, flat, [](c10d::ProcessGroupGloo& g, std::vector<at::Tensor>& one) {
    return g.broadcast(one);
  });
  for (size_t i = 0; i < buckets.size(); ++i) {
    buckets[i].flat = flat[i];
    scatter_back(buckets[i], tensors);
  }
}

bool DataParallelGroup::broadcast_flag(bool value) {
  std::vector<torch::Tensor> v{torch::tensor({value ? 1 : 0}, torch::kInt32)};
  run_collective(*impl_->gloo, v, [](c10d::ProcessGroupGloo& g, std::vector<at::Tensor>& one) {
    return g.broadcast(one);
  });
  return v[0].item<int>() != 0;
}

std::string DataParallelGroup::share_from_root(const std::string& key, const std::string& value_on_root) {
  const std::string k = impl_->key("share/" + key);
  if (is_root()) {
    impl_->store->set(k, to_bytes(value_on_root));
    return value_on_root;
  }
  return to_text(impl_->store->get(k));
}

void DataParallelGroup::require_same(const std::string& what, const std::string& text,
                                     std::string (*describe)(const std::string&, const std::string&)) {
  const std::string k = impl_->key("same/" + what);
  if (is_root()) impl_->store->set(k, to_bytes(text));
  std::string verdict;
  if (!is_root()) {
    const std::string root_text = to_text(impl_->store->get(k));
    if (root_text != text) {
      verdict = "rank " + std::to_string(env_.rank) + "'s " + what + " differ from rank 0's";
      if (describe != nullptr) {
        const std::string d = describe(root_text, text);
        if (!d.empty()) verdict += ": " + d;
      }
    }
  }
  impl_->store->set(k + "/" + std::to_string(env_.rank), to_bytes(verdict));
  std::string first;
  for (int r = 1; r < env_.world_size; ++r) {
    const std::string v = to_text(impl_->store->get(k + "/" + std::to_string(r)));
    if (!v.empty() && first.empty()) first = v;
  }
  if (!first.empty()) throw Error(first);
}

void DataParallelGroup::require_identical(const std::string& what, const std::vector<torch::Tensor>& tensors) {
  const std::string k = impl_->key("checksum/" + what);
  const std::string mine = std::to_string(tensor_checksum(tensors));
  impl_->store->set(k + "/" + std::to_string(env_.rank), to_bytes(mine));
  const std::string root = to_text(impl_->store->get(k + "/0"));
  for (int r = 1; r < env_.world_size; ++r) {
    if (to_text(impl_->store->get(k + "/" + std::to_string(r))) != root)
      throw Error("rank " + std::to_string(r) + "'s " + what + " differ from rank 0's (checksums)");
  }
}

void DataParallelGroup::barrier() { impl_->gloo->barrier()->wait(); }

void DataParallelGroup::report_progress(int64_t step) {
  impl_->store->set("progress/" + std::to_string(env_.rank), to_bytes(std::to_string(step)));
}

void DataParallelGroup::report_abort() {
  try {
    impl_->store->set("aborted/" + std::to_string(env_.rank), to_bytes("1"));
  } catch (const std::exception&) {
  }
}

std::string DataParallelGroup::describe_lost_ranks(int64_t step) {
  std::string gone, silent;
  const std::string here = host_name();
  try {
    impl_->store->setTimeout(std::chrono::milliseconds(2000));
    for (int r = 0; r < env_.world_size; ++r) {
      if (r == env_.rank) continue;
      const std::string id = std::to_string(r);
      if (impl_->store->check({"aborted/" + id})) continue;  // stopped because another did
      // A rank on this machine is gone when its process is.
      const std::string where = to_text(impl_->store->get("rank/" + id));
      const auto space = where.rfind(' ');
      if (space != std::string::npos && where.substr(0, space) == here) {
        const long pid = std::stol(where.substr(space + 1));
        // The kernel closes a killed process's sockets (the exchange sees
        // the end) before the process is a zombie: look again for a while.
        bool is_gone = process_gone(static_cast<pid_t>(pid));
        for (int tries = 0; !is_gone && tries < 40; ++tries) {
          std::this_thread::sleep_for(std::chrono::milliseconds(50));
          is_gone = process_gone(static_cast<pid_t>(pid));
        }
        if (is_gone) {
          gone += std::string(gone.empty() ? "" : ", ") + "rank " + id + " (pid " + std::to_string(pid) + ")";
          continue;
        }
      }
      const std::string k = "progress/" + id;
      const int64_t last = impl_->store->check({k}) ? std::stoll(to_text(impl_->store->get(k))) : 0;
      if (last < step)
        silent += std::string(silent.empty() ? "" : ", ") + "rank " + id + " (last heard at step " +
                  std::to_string(last) + ")";
    }
  } catch (const std::exception&) {
    return "rank 0, which hosts the rendezvous store, is gone";
  }
  if (!gone.empty()) return gone + (gone.find(',') == std::string::npos ? " is gone" : " are gone");
  if (!silent.empty()) return silent + " stopped answering";
  return "a rank stopped answering during the exchange";
}

#else  // no Gloo headers: one process only

bool data_parallel_available() { return false; }

struct DataParallelGroup::Impl {};

DataParallelGroup::DataParallelGroup(const DistributedEnvironment& env, torch::Device device,
                                     std::chrono::milliseconds timeout)
    : env_(env) {
  (void)device;
  (void)timeout;
  throw Error("this build of libtaptr has no data-parallel training (c10d's Gloo headers were not found at build "
              "time; on Debian install libgloo-dev and reconfigure)");
}
DataParallelGroup::~DataParallelGroup() = default;
void DataParallelGroup::allreduce_sum(torch::Tensor&) {}
void DataParallelGroup::allreduce_mean(std::vector<torch::Tensor>&, int64_t) {}
void DataParallelGroup::broadcast(std::vector<torch::Tensor>&) {}
bool DataParallelGroup::broadcast_flag(bool value) { return value; }
std::string DataParallelGroup::share_from_root(const std::string&, const std::string& v) { return v; }
void DataParallelGroup::require_same(const std::string&, const std::string&,
                                     std::string (*)(const std::string&, const std::string&)) {}
void DataParallelGroup::require_identical(const std::string&, const std::vector<torch::Tensor>&) {}
void DataParallelGroup::barrier() {}
void DataParallelGroup::report_progress(int64_t) {}
void DataParallelGroup::report_abort() {}
std::string DataParallelGroup::describe_lost_ranks(int64_t) { return ""; }

#endif

}  // namespace taptr
