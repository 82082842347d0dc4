#!/bin/sh
# Streaming speed of the default model with 1 and 2 CPU threads, with
# LibTorch's OpenMP workers spinning (the default) or sleeping
# (OMP_WAIT_POLICY=PASSIVE) while they wait, and with the automatic count of
# the taptr element (--threads auto), on an idle machine and while one busy
# process holds a core. Prints one line per run; the figures are quoted
# in docs/performance.md.
# Usage: tools/threads-under-load.sh [FRAMES]   (default 100)
set -eu
cd "$(dirname "$0")/.."
frames=${1:-100}
bench=build/tools/taptr-bench
run() {
  load=$1 threads=$2 policy=$3
  wait_env="-u OMP_WAIT_POLICY"
  [ "$policy" = passive ] && wait_env="OMP_WAIT_POLICY=PASSIVE"
  # $wait_env is split on purpose: env's own arguments.
  line=$(env $wait_env "$bench" --model default --size 256 --points 256 --frames "$frames" --stream \
    --threads "$threads" 2>/dev/null | grep -E "^(threads auto|fps=)" | tr "\n" " ")
  echo "load=$load threads=$threads wait=$policy $line"
}
for spec in "1 spin" "2 spin" "2 passive" "auto spin"; do
  set -- $spec
  run idle "$1" "$2"
done
sh -c 'while :; do :; done' &
busy=$!
trap 'kill $busy 2>/dev/null' EXIT INT TERM
for spec in "1 spin" "2 spin" "2 passive" "auto spin"; do
  set -- $spec
  run one-core-busy "$1" "$2"
done
