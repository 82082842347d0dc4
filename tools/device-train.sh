#!/bin/bash
# SPDX-License-Identifier: LGPL-2.1-or-later
#
# One training run on a GPU machine that has PyTorch but no GStreamer or
# OpenCV (docs/training.md, "Training on a GPU"). Builds libtaptr and
# taptr-train alone (-Dlib_only=true) against the LibTorch of the Python
# torch package, resumes a copy of a checkpoint (or starts from the shipped
# model with a fresh optimizer and a warm-up), trains for a fixed number of
# minutes and leaves the checkpoint, its log and the exported EMA model in
# OUT_DIR.
#
#   tools/device-train.sh OUT_DIR MINUTES [taptr-train options...]
#
# Environment:
#   CHECKPOINT  checkpoint directory to resume; default: none, a new run from
#               the shipped model (--init default --warmup-steps 50, unless the
#               options give --init or --config)
#   TEXTURES    texture bank of the run (default textures.safetensors; it
#               must travel with the tree, the GPU machine lacks the photos)
#   DEVICE      cuda (default), cuda:N or cpu (a dry run)
#   BUILD_DIR   build directory (default build-device; an existing one is reused)
#   PYTHON      interpreter with torch (default python3)
set -euo pipefail

if [ $# -lt 2 ]; then
  echo "usage: $0 OUT_DIR MINUTES [taptr-train options...]" >&2
  exit 2
fi
out=$1
minutes=$2
shift 2
checkpoint=${CHECKPOINT:-none}
textures=${TEXTURES:-textures.safetensors}
device=${DEVICE:-cuda}
build=${BUILD_DIR:-build-device}
python=${PYTHON:-python3}

fail() { echo "device-train: $*" >&2; exit 1; }
[[ $minutes =~ ^[0-9]+([.][0-9]+)?$ ]] || fail "MINUTES must be a number, got '$minutes'"
[ -f "$textures" ] || fail "no texture bank at $textures (tools/make-texture-bank --out $textures, then carry it)"
if [ "$checkpoint" != none ]; then
  [ -f "$checkpoint/trainer.json" ] || fail "no checkpoint in $checkpoint"
fi

if [ ! -f "$build/build.ninja" ]; then
  torch_dir=$("$python" -c 'import os, torch; print(os.path.dirname(torch.__file__))') ||
    fail "$python cannot import torch"
  meson setup "$build" -Dlibtorch="$torch_dir" -Dlib_only=true >/dev/null
fi
ninja -C "$build" tools/taptr-train >/dev/null

mkdir -p "$out"
if [ "$checkpoint" != none ] && [ ! -f "$out/trainer.json" ]; then
  cp -r "$checkpoint"/. "$out"/
fi
start=$(grep -o '"step": [0-9]*' "$out/trainer.json" 2>/dev/null | grep -o '[0-9]*$' || echo 0)
init=()
if [ ! -f "$out/trainer.json" ] && [[ " $* " != *" --init "* ]] && [[ " $* " != *" --config "* ]]; then
  init=(--init default --warmup-steps 50)
fi

# --steps far ahead: the clock ends the run (with a checkpoint); a resumed
# run keeps its schedule unless the options give --lr-drops.
"$build/tools/taptr-train" --out "$out" --steps 100000000 --textures "$textures" --device "$device" \
  --max-minutes "$minutes" "${init[@]}" "$@" 2>&1 | tr '\r' '\n' | grep -v '^\[' || true
step=$(grep -o '"step": [0-9]*' "$out/trainer.json" | grep -o '[0-9]*$') || fail "the run left no checkpoint"
[ "$step" -gt "$start" ] || fail "no step was trained (from step $start)"

# Export from a copy, so that the run's own directory is left as it was.
copy="$out.export-copy"
rm -rf "$copy"
cp -r "$out" "$copy"
"$build/tools/taptr-train" --out "$copy" --steps "$step" --textures "$textures" --device "$device" \
  --export "$out/model-step$step.safetensors" >/dev/null 2>&1 || fail "export failed"
rm -rf "$copy"
echo "device-train: steps $start -> $step in $out; EMA model: $out/model-step$step.safetensors"
