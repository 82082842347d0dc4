#!/bin/sh
# Runs the libFuzzer harnesses of fuzz/ one after another (it builds
# nothing: build them first, see docs/hardening.md) and prints one summary
# line per fuzzer: duration, executions, crashes, corpus size.
#
# Usage: fuzz/run-fuzzers.sh [SECONDS [NAME...]]
#   SECONDS  run time of each fuzzer (default 600)
#   NAME     safetensors, model_config, tap_clip, query_file (default: all)
# Environment: FUZZ_BUILD_DIR (default build-fuzz), FUZZ_WORK_DIR (default
# $FUZZ_BUILD_DIR/fuzz-work: the growing corpora, crash artifacts and logs).
#
# Each fuzzer first replays the committed seeds of fuzz/corpus/<name> (inputs
# of bugs found before among them), then fuzzes with -timeout=10 (seconds per
# input) and -rss_limit_mb=2048. New inputs go to the working corpus, never
# into fuzz/corpus. Exit status: 0 if no fuzzer found a crash, 1 otherwise.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
secs=${1:-600}
[ $# -gt 0 ] && shift
names=${*:-safetensors model_config tap_clip query_file}
build=${FUZZ_BUILD_DIR:-$(dirname "$here")/build-fuzz}
work=${FUZZ_WORK_DIR:-$build/fuzz-work}
case $secs in *[!0-9]*|'') echo "run-fuzzers: SECONDS must be a number, got '$secs'" >&2; exit 2 ;; esac

status=0
summary=""
for name in $names; do
  bin=$build/fuzz/fuzz_$name
  if [ ! -x "$bin" ]; then
    echo "run-fuzzers: $bin is not built (CC=clang CXX=clang++ meson setup build-fuzz -Dfuzzing=true && ninja -C build-fuzz fuzzers)" >&2
    exit 2
  fi
  corpus=$work/corpus/$name
  artifacts=$work/artifacts/$name
  log=$work/fuzz_$name.log
  mkdir -p "$corpus" "$artifacts"
  set -- -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="$artifacts/"
  [ -f "$here/dict/$name.dict" ] && set -- "$@" -dict="$here/dict/$name.dict"
  echo "run-fuzzers: fuzz_$name for $secs s (log: $log)"
  start=$(date +%s)
  rc=0
  # The working corpus first (new inputs are written there), the seeds second.
  "$bin" "$@" "$corpus" "$here/corpus/$name" > "$log" 2>&1 || rc=$?
  elapsed=$(( $(date +%s) - start ))
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -n 1)
  [ -n "$execs" ] || execs=$(sed -n 's/^Done \([0-9]*\) runs.*/\1/p' "$log" | tail -n 1)
  # crash-, leak-, timeout- and oom- inputs written by this run.
  crashes=$(find "$artifacts" -type f ! -name 'slow-unit-*' -newermt "@$start" | wc -l)
  [ "$rc" -eq 0 ] || [ "$crashes" -gt 0 ] || crashes="1 (exit status $rc, no artifact)"
  files=$(find "$corpus" -type f | wc -l)
  bytes=$(find "$corpus" -type f -printf '%s\n' | awk '{ s += $1 } END { print s + 0 }')
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -n 1)
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -n 1 | cut -d' ' -f2)
  # libFuzzer's own count of its corpus (units/size, seeds that add coverage included).
  units=$(grep -o 'corp: [^ ]*' "$log" | tail -n 1 | cut -d' ' -f2)
  line="fuzz_$name: ${elapsed} s, ${execs:-?} executions (${rate:-?}/s), ${crashes} crashes, corpus ${units:-?} (${files} new files, ${bytes} bytes), cov ${cov:-?}"
  echo "$line"
  summary="$summary$line
"
  [ "$crashes" = 0 ] || status=1
done
printf '\nsummary (%s s each):\n%s' "$secs" "$summary"
exit $status
