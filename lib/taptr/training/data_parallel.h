// Data-parallel training on PyTorch's c10d: ranks in the torchrun
// convention (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT), a
// rendezvous through c10d's TCPStore hosted by rank 0, and a process group
// (Gloo on CPU; NCCL for CUDA tensors when built with it) for the gradient
// all-reduce, the broadcast of the weights and the checks that every rank
// holds the same ones. See docs/training.md, "Several processes".
#pragma once

#include <torch/torch.h>

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace taptr {

struct DistributedEnvironment {
  int rank = 0;
  int world_size = 1;
  int local_rank = 0;
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;

  // From RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT; a single
  // process (rank 0 of 1) when WORLD_SIZE is unset. Throws taptr::Error on
  // malformed or inconsistent values.
  static DistributedEnvironment from_environment();
  bool distributed() const { return world_size > 1; }
};

// Whether this build can run several ranks (c10d's Gloo headers were found).
bool data_parallel_available();

class DataParallelGroup {
 public:
  // Rendezvous with the other ranks (TCPStore on MASTER_ADDR:MASTER_PORT,
  // rank 0 listening) and the process group. `timeout` bounds the
  // rendezvous and every collective: a rank that hangs makes the others
  // fail after it; one that dies makes them fail at once (its sockets close).
  DataParallelGroup(const DistributedEnvironment& env, torch::Device device, std::chrono::milliseconds timeout);
  ~DataParallelGroup();
  DataParallelGroup(const DataParallelGroup&) = delete;
  DataParallelGroup& operator=(const DataParallelGroup&) = delete;

  int rank() const { return env_.rank; }
  int world_size() const { return env_.world_size; }
  bool is_root() const { return env_.rank == 0; }

  // Sum over ranks, in place (any device the group serves).
  void allreduce_sum(torch::Tensor& t);
  // Mean over ranks of every tensor, in place: flattened into buckets of
  // about `bucket_bytes` per dtype and device, all buckets in flight at once.
  void allreduce_mean(std::vector<torch::Tensor>& tensors, int64_t bucket_bytes = 16 << 20);
  // Rank 0's values into every rank's tensors, in place.
  void broadcast(std::vector<torch::Tensor>& tensors);
  bool broadcast_flag(bool value);
  // Rank 0's bytes to every rank, through the store (one key per use).
  std::string share_from_root(const std::string& key, const std::string& value_on_root);
  // Throws taptr::Error on every rank when some rank's text differs from
  // rank 0's, naming the rank and (through `describe`) the difference.
  void require_same(const std::string& what, const std::string& text,
                    std::string (*describe)(const std::string& root_text, const std::string& own_text) = nullptr);
  // Throws taptr::Error on every rank unless every rank's tensors hash to
  // the same bytes (FNV-1a over the raw data).
  void require_identical(const std::string& what, const std::vector<torch::Tensor>& tensors);
  void barrier();

  // Steps reach the store as a heartbeat, so that a rank that stops
  // answering can be named: a rank on this machine whose process is gone,
  // else one whose last step is behind: "rank 1 (last heard at step 12)".
  void report_progress(int64_t step);
  // Marks this rank as one that stops because of another's failure (so
  // that it is not named as the cause).
  void report_abort();
  std::string describe_lost_ranks(int64_t step);

 private:
  struct Impl;
  DistributedEnvironment env_;
  std::unique_ptr<Impl> impl_;
};

// 64-bit FNV-1a hash of the tensors' bytes (contiguous CPU copies), in order.
uint64_t tensor_checksum(const std::vector<torch::Tensor>& tensors);

}  // namespace taptr
