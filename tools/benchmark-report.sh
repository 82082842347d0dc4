#!/bin/sh
# Runs the benchmarks quoted in docs/performance.md, one after the other,
# and keeps each tool's output in OUTDIR (default build/benchmarks).
# Usage: tools/benchmark-report.sh [OUTDIR]
set -eu
cd "$(dirname "$0")/.."
out=${1:-build/benchmarks}
mkdir -p "$out"
bench=build/tools/taptr-bench
run() {
  name=$1; shift
  echo "== $name: taptr-bench $*"
  "$bench" "$@" > "$out/$name.txt" 2> "$out/$name.log"
  tail -1 "$out/$name.txt"
}
run offline-full-256 --model full --size 256 --frames 24 --points 64 --threads 2
run offline-full-512 --model full --size 512 --frames 24 --points 64 --threads 2
run stream-full-256 --model full --size 256 --frames 2000 --points 64 --stream --threads 2
run stream-full-256-low-latency --model full --size 256 --frames 200 --points 64 --stream --mode low-latency --threads 2
for n in 16 64 256 1024; do
  run stream-tiny-256-$n --model tiny-r18 --size 256 --frames 300 --points $n --stream --threads 2
done
