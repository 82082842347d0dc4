// Local ranks for `taptr-train --nproc N`: the same command run N times on
// this machine with the torchrun environment (RANK, WORLD_SIZE, LOCAL_RANK,
// MASTER_ADDR, MASTER_PORT), watched until all have ended.
#pragma once

#include <string>
#include <vector>

namespace taptr_cli {

// Runs `args` (argv[0] first, without --nproc) as `nproc` ranks. When one
// fails, the others get `grace_seconds` to stop by themselves (they notice
// at their next exchange) before they are terminated. Prints one line
// naming the first rank that failed; returns 0 when every rank succeeded,
// else that rank's exit status (128 + signal when it was killed).
int run_local_ranks(int nproc, const std::vector<std::string>& args, double grace_seconds, const char* program);

}  // namespace taptr_cli
