#!/bin/bash
# Runs every script of pipelines/ on a small generated input with the test
# model and checks what it wrote. Run by `meson test pipelines` (which sets
# GST_PLUGIN_PATH_1_0 etc.); also runs by hand from the repository root.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
data=${TAPTR_TEST_DATA:-$root/tests/data}
work=${TAPTR_TEST_SCRATCH:-/tmp}/pipelines
rm -rf "$work"
mkdir -p "$work"
cd "$work"

export MODEL=$data/official-v1/tiny-r18.weights.safetensors DEVICE=cpu THREADS=1 INPUT_SIZE=64
unset POINTS GRID GRID_REGION QUERY_FILE TRACKS TAPTR_EXTRA OVERLAY_EXTRA
failures=0
fail() {
  echo "FAIL: $*" >&2
  failures=$((failures + 1))
}
# Frames in a file: the buffers its demuxer gives.
count_frames() {
  gst-launch-1.0 filesrc "location=$1" ! "$2" ! fakesink silent=false -v 2>&1 | grep -c 'chain' || true
}
csv_rows() {
  if [ -r "$1" ]; then echo $(($(wc -l < "$1") - 1)); else echo -1; fi
}
header_ok() {
  [ "$(head -n 1 "$1")" = "frame,pts_ns,id,x,y,visible,visibility,segment,stream_time_ns" ]
}
step() {
  echo "=== $*" >&2
}

step "generated input: 24 frames of 96x64 H.264 in MP4"
gst-launch-1.0 -q videotestsrc pattern=ball num-buffers=24 ! video/x-raw,width=96,height=64,framerate=15/1 ! \
  x264enc ! mp4mux ! filesink location=input.mp4
[ "$(count_frames input.mp4 qtdemux)" = 24 ] || fail "generated input"

step file-to-tracks-csv.sh
out=$(GRID=3 "$root/pipelines/file-to-tracks-csv.sh" input.mp4 tracks.csv 2> tracks.log) || fail "file-to-tracks-csv.sh exited $?"
[ "$out" = "wrote tracks.csv" ] || fail "file-to-tracks-csv.sh printed \"$out\""
header_ok tracks.csv || fail "tracks.csv header: $(head -n 1 tracks.csv)"
[ "$(csv_rows tracks.csv)" = $((24 * 9)) ] || fail "tracks.csv has $(csv_rows tracks.csv) rows, expected $((24 * 9))"

step file-to-annotated-video.sh
out=$(GRID=2 TRACKS=annotated.csv "$root/pipelines/file-to-annotated-video.sh" input.mp4 annotated.mp4 2> annotated.log) ||
  fail "file-to-annotated-video.sh exited $?"
echo "$out" | grep -qx "wrote annotated.mp4" || fail "file-to-annotated-video.sh printed \"$out\""
[ "$(count_frames annotated.mp4 qtdemux)" = 24 ] || fail "annotated.mp4 has $(count_frames annotated.mp4 qtdemux) frames"
[ "$(csv_rows annotated.csv)" = $((24 * 4)) ] || fail "annotated.csv has $(csv_rows annotated.csv) rows"

step video-editing.sh
out=$(GRID=3 GRID_REGION=20,10,40,30 TRACKS=edited.csv "$root/pipelines/video-editing.sh" input.mp4 edited.mp4 \
  2> edited.log) || fail "video-editing.sh exited $?"
echo "$out" | grep -qx "wrote edited.mp4" || fail "video-editing.sh printed \"$out\""
[ "$(count_frames edited.mp4 qtdemux)" = 24 ] || fail "edited.mp4 has $(count_frames edited.mp4 qtdemux) frames"
[ "$(csv_rows edited.csv)" = $((24 * 9)) ] || fail "edited.csv has $(csv_rows edited.csv) rows"
# The grid is inside the region on the first frame.
awk -F, 'NR > 1 && $1 == 0 && ($4 < 20 || $4 > 59 || $5 < 10 || $5 > 39) { bad = 1 } END { exit bad }' edited.csv ||
  fail "edited.csv: first-frame points outside the region"
# Without GRID_REGION the region comes from the file's frame size.
GRID=2 "$root/pipelines/video-editing.sh" input.mp4 edited-default.mp4 > /dev/null 2> edited-default.log ||
  fail "video-editing.sh with the default region exited $?"
grep -q "region 24,16,48,32" edited-default.log || fail "default region: $(grep region edited-default.log)"

step "camera-preview.sh (a live test source instead of a camera)"
SOURCE="videotestsrc is-live=true pattern=ball num-buffers=30" CAMERA_CAPS="video/x-raw,width=96,height=64,framerate=30/1" \
  SINK="fakesink sync=true" GRID=2 TRACKS=camera.csv "$root/pipelines/camera-preview.sh" > camera.out 2> camera.log ||
  fail "camera-preview.sh exited $?"
grep -qx "wrote camera.csv" camera.out || fail "camera-preview.sh printed \"$(cat camera.out)\""
# The leaky queue may drop frames when inference is slow: some, not all, frames.
rows=$(csv_rows camera.csv)
[ "$rows" -gt 0 ] && [ $((rows % 4)) = 0 ] && [ "$rows" -le $((30 * 4)) ] || fail "camera.csv has $rows rows"

step "rtp-h264-loopback.sh all (sender, tracking relay, receiver)"
port=$((20000 + ($$ % 5000) * 2))
out=$(NUM_BUFFERS=45 SIZE=96x64 PORT_IN=$port PORT_OUT=$((port + 1)) OUTPUT=received.mkv TRACKS=relay.csv GRID=2 \
  SETTLE=4 timeout 300 "$root/pipelines/rtp-h264-loopback.sh" all 2> rtp.log) || fail "rtp-h264-loopback.sh exited $?"
echo "$out" | grep -qx "wrote received.mkv" || fail "rtp-h264-loopback.sh printed \"$out\""
received=$(count_frames received.mkv matroskademux)
# UDP: the first frames may go before the relay listens; most must arrive.
[ "$received" -ge 30 ] || fail "received.mkv has $received frames of 45"
rows=$(csv_rows relay.csv)
[ "$rows" -ge $((30 * 4)) ] && [ $((rows % 4)) = 0 ] || fail "relay.csv has $rows rows"

if [ "$failures" -ne 0 ]; then
  echo "$failures failures; logs in $work" >&2
  exit 1
fi
echo "all pipelines passed" >&2
