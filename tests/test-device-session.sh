#!/bin/bash
# The GPU session script as a dry run on the CPU (DEVICE=cpu): it builds the
# targets it needs in the existing build, runs the parity test and the
# benchmarks, continues a small run for 2 steps, and leaves the state and
# logs in OUT. Usage: test-device-session.sh SRCDIR BUILDDIR TMPDIR
set -u
src=$1 build=$2 tmp=$3
rm -rf "$tmp" && mkdir -p "$tmp"
fail() { echo "FAIL: $*"; exit 1; }
# A small run to continue: the fixtures' tiny model at 128x128, 8-frame clips.
"$build/tools/taptr-train" --out "$tmp/state" --init "$src/tests/data/official-v1/tiny-r18.weights.safetensors" \
  --steps 1 --frames 8 --points 16 --val-clips 0 --validate-every 0 --threads 2 >"$tmp/state.log" 2>&1 ||
  { cat "$tmp/state.log"; fail "could not make the run to continue"; }
cd "$src"
OUT=$tmp/out STATE=$tmp/state TEXTURES=none DEVICE=cpu BUILD_DIR=$build BENCH_FRAMES=2 BENCH_MODELS=tiny-r18 STEPS=2 \
  tools/device-session.sh 10 || { cat "$tmp/out/session.log"; fail "device-session.sh exited $?"; }
cat "$tmp/out/session.log"
grep -q 'parity on cpu: passed (5 clips)' "$tmp/out/session.log" || { tail -20 "$tmp/out/parity.log"; fail "parity not passed"; }
[ "$(grep -c '^fps=' "$tmp/out/bench.log")" -eq 2 ] || { cat "$tmp/out/bench.log"; fail "bench.log lacks the two benchmarks"; }
grep -q '"step": 3' "$tmp/out/run/trainer.json" || fail "the run did not go from step 1 to 3"
# Its stretch ends annealed at the campaign's next curve point, as the driver's do.
grep -q '"lr_drop_steps": \[350, 450\]' "$tmp/out/run/trainer.json" || fail "not the driver's schedule for step 500"
[ -f "$tmp/out/run/model-step3.safetensors" ] || fail "no exported model"
grep -q '"step": 1' "$tmp/state/trainer.json" || fail "the given state was changed"
# Bad input: no OUT, a bad MINUTES, a missing bank.
tools/device-session.sh 10 >/dev/null 2>&1 && fail "ran without OUT"
OUT=$tmp/x tools/device-session.sh soon 2>&1 | grep -q 'MINUTES must be a number' || fail "a bad MINUTES"
echo "device-session dry run: OK"
