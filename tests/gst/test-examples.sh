#!/bin/bash
# Runs the examples (the C app given as $1, the Python app) on a short test
# stream and checks they print every point of every frame.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
c_app=$(readlink -f "$1")
data=${TAPTR_TEST_DATA:-$root/tests/data}
model=$data/official-v1/tiny-r18.weights.safetensors
args=(--model "$model" --points "10,10;30,20" --frames 12 --input-size 64 --threads 1)
failures=0
work=${TAPTR_TEST_SCRATCH:-/tmp}/examples
mkdir -p "$work"
cd "$work"

check() {  # name, output file, error file
  local lines frames
  lines=$(grep -c '^frame [0-9]* pts [^ ]* id [01] x [0-9.]* y [0-9.]* visible [01] visibility [0-9.]* tracking$' "$2" || true)
  frames=$(grep -c '^frame ' "$2" || true)
  if [ "$lines" != 24 ] || [ "$frames" != 24 ]; then
    echo "FAIL: $1 printed $lines well-formed point lines of $frames, expected 24:" >&2
    head -n 5 "$2" "$3" >&2
    failures=$((failures + 1))
  fi
  # Each of the 12 frames with both points, in order.
  if ! awk '{ print $2 }' "$2" | uniq -c | awk '$1 != 2 { bad = 1 } END { exit bad || NR != 12 }'; then
    echo "FAIL: $1: not 2 points on each of 12 frames" >&2
    failures=$((failures + 1))
  fi
}

"$c_app" "${args[@]}" > c.out 2> c.err || { echo "FAIL: C example exited $?" >&2; cat c.err >&2; failures=$((failures + 1)); }
check "C example" c.out c.err
/usr/bin/python3 "$root/examples/print_points.py" "${args[@]}" > py.out 2> py.err ||
  { echo "FAIL: Python example exited $?" >&2; cat py.err >&2; failures=$((failures + 1)); }
check "Python example (meta)" py.out py.err
/usr/bin/python3 "$root/examples/print_points.py" "${args[@]}" --messages > pym.out 2> pym.err ||
  { echo "FAIL: Python example --messages exited $?" >&2; cat pym.err >&2; failures=$((failures + 1)); }
check "Python example (messages)" pym.out pym.err
# All three print the same.
for f in py.out pym.out; do
  cmp -s c.out "$f" || { echo "FAIL: c.out and $f differ" >&2; diff c.out "$f" | head >&2; failures=$((failures + 1)); }
done
# A model that does not load: a clear error and a non-zero exit.
if "$c_app" --model /nonexistent.safetensors --frames 2 > /dev/null 2> bad.err; then
  echo "FAIL: C example succeeded without a model" >&2
  failures=$((failures + 1))
fi
grep -q "nonexistent.safetensors" bad.err || { echo "FAIL: no error naming the model:" >&2; cat bad.err >&2; failures=$((failures + 1)); }
[ "$failures" = 0 ] || exit 1
echo "examples passed" >&2
