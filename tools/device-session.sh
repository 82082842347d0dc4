#!/bin/bash
# SPDX-License-Identifier: LGPL-2.1-or-later
#
# A GPU session in one command (docs/training.md, "A GPU session"): on a
# machine with PyTorch (CUDA) but no GStreamer or OpenCV, from the
# repository root,
#
#   OUT=DIR tools/device-session.sh MINUTES
#
#   1. builds libtaptr, its parity test, taptr-bench and taptr-train alone
#      (-Dlib_only=true) against the Python torch package's LibTorch;
#   2. checks parity with the official fixtures on the device
#      (TAPTR_TEST_DEVICE: tests/test_parity.cpp) -> OUT/parity.log;
#   3. records taptr-bench (offline and --stream, 256 points at 256x256)
#      for the full official config and the default model -> OUT/bench.log;
#   4. continues the campaign for the minutes left: the run in STATE (a
#      copy of the campaign's run/ directory; without one, a new run from
#      the shipped model with the campaign's recipe) trains into OUT/run,
#      which is left with its checkpoint, log and exported EMA model.
#
# Environment:
#   STATE      the campaign run to continue (default campaign-run, if there)
#   TEXTURES   its texture bank (default campaign-textures.safetensors; none:
#              no bank, for a run that has none)
#   DEVICE     cuda (default), cuda:N, or cpu for a dry run
#   BUILD_DIR  build directory (default build-device; an existing one is reused)
#   PYTHON     interpreter with torch (default python3)
#   BENCH_FRAMES  frames per benchmark (default 64)
#   BENCH_MODELS  the benchmarked models (default "full default")
#   STEPS      at most this many steps in the session (default: the clock decides)
set -uo pipefail

fail() { echo "device-session: $*" >&2; exit 1; }
[ $# -eq 1 ] || fail "usage: OUT=DIR $0 MINUTES"
minutes=$1
[[ $minutes =~ ^[0-9]+([.][0-9]+)?$ ]] || fail "MINUTES must be a number, got '$minutes'"
out=${OUT:-}
[ -n "$out" ] || fail "set OUT to the directory that comes back"
state=${STATE:-campaign-run}
textures=${TEXTURES:-campaign-textures.safetensors}
device=${DEVICE:-cuda}
build=${BUILD_DIR:-build-device}
python=${PYTHON:-python3}
bench_frames=${BENCH_FRAMES:-64}
bench_models=${BENCH_MODELS:-full default}
steps=${STEPS:-}
start=$(date +%s)
mkdir -p "$out"
log=$out/session.log
say() { echo "device-session: $*" | tee -a "$log"; }
left_minutes() { echo "$minutes $start $(date +%s)" | awk '{ printf "%.2f", $1 - ($3 - $2) / 60 }'; }

# 1. Build.
if [ ! -f "$build/build.ninja" ]; then
  torch_dir=$("$python" -c 'import os, torch; print(os.path.dirname(torch.__file__))') ||
    fail "$python cannot import torch"
  meson setup "$build" -Dlibtorch="$torch_dir" -Dlib_only=true >>"$log" 2>&1 || fail "meson setup failed (see $log)"
fi
ninja -C "$build" tests/test_parity tools/taptr-bench tools/taptr-train >>"$log" 2>&1 || fail "build failed (see $log)"
say "built in $(( $(date +%s) - start )) s"

# 2. Parity on the device.
if TAPTR_TEST_DEVICE=$device CK_FORK=no "$build/tests/test_parity" >"$out/parity.log" 2>&1; then
  say "parity on $device: passed ($(grep -c 'comparisons, 0 failed' "$out/parity.log") clips)"
else
  say "parity on $device: FAILED (see parity.log)"
fi

# 3. Benchmarks: the official full config (random weights) and the default model.
: >"$out/bench.log"
for model in $bench_models; do
  for mode in offline stream; do
    flag=()
    [ $mode = stream ] && flag=(--stream)
    echo "== --model $model --points 256 --device $device ($mode)" >>"$out/bench.log"
    "$build/tools/taptr-bench" --model "$model" --device "$device" --size 256 --points 256 \
      --frames "$bench_frames" "${flag[@]}" >>"$out/bench.log" 2>&1 || say "taptr-bench --model $model ($mode) failed"
  done
done
say "benchmarks in bench.log"

# 4. The campaign for the minutes left (a minute kept for the export).
train_minutes=$(left_minutes | awk '{ m = $1 - 1; if (m < 0) m = 0; printf "%.2f", m }')
if awk "BEGIN { exit !($train_minutes < 0.5) }"; then
  say "no time left to train"
  exit 0
fi
bank=()
if [ "$textures" != none ]; then
  [ -f "$textures" ] || fail "no texture bank at $textures (copy the campaign's textures-v2.safetensors, or a smaller tools/make-texture-bank --count N)"
  bank=(--textures "$textures")
fi
run=$out/run
mkdir -p "$run"
if [ -f "$state/trainer.json" ] && [ ! -f "$run/trainer.json" ]; then
  cp -r "$state"/. "$run"/
fi
checkpoint_step() { grep -o '"step": [0-9]*' "$run/trainer.json" 2>/dev/null | grep -o '[0-9]*$'; }
export_ema() {  # the EMA weights of the checkpoint as run/model-stepN.safetensors
  local copy=$out/export-copy
  rm -rf "$copy" && cp -r "$run" "$copy"
  "$build/tools/taptr-train" --out "$copy" --steps "$1" "${bank[@]}" --device "$device" \
    --export "$run/model-step$1.safetensors" >>"$log" 2>&1 || say "export of step $1 failed"
  rm -rf "$copy"
}
first=$(checkpoint_step || echo 0)
step=$first
last=100000000
[ -n "$steps" ] && last=$((first + steps))
say "training on $device for $train_minutes minutes from step $first"
# In the driver's stretches (tools/training-campaign --stretch-args): each ends annealed at the
# campaign's next curve point, with the recipe changes due (and the recipe itself for a new run);
# the EMA weights of each curve point reached are exported for tools/training-campaign to score.
while [ "$step" -lt "$last" ]; do
  left=$(left_minutes | awk '{ m = $1 - 1; if (m < 0) m = 0; printf "%.2f", m }')
  awk "BEGIN { exit !($left >= 0.5) }" || break
  from=$step
  [ -f "$run/trainer.json" ] || from=new
  mapfile -t stretch < <("$python" tools/training-campaign --stretch-args "$from")
  [ "${stretch[0]:-}" = --steps ] || fail "tools/training-campaign --stretch-args $from gave no stretch"
  point=${stretch[1]}
  target=$(( point < last ? point : last ))
  stretch[1]=$target  # the session's own limit; the schedule stays the curve point's
  "$build/tools/taptr-train" --out "$run" "${stretch[@]}" "${bank[@]}" --device "$device" \
    --max-minutes "$left" >>"$out/train.log" 2>&1 ||
    fail "training failed: $(tr '\r' '\n' <"$out/train.log" | tail -1)"
  step=$(checkpoint_step) || fail "the run left no checkpoint (see train.log)"
  [ "$step" -eq "$point" ] && export_ema "$step"
  [ "$step" -lt "$target" ] && break  # the clock stopped it
done
[ -f "$run/model-step$step.safetensors" ] || export_ema "$step"
say "steps $first -> $step in run/ ($(tail -1 "$out/train.log" | tr '\r' '\n' | tail -1))"
