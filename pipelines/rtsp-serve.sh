#!/bin/bash
# Serves the annotated video of a file, a camera or an RTSP stream as an RTSP
# stream (H.264), and writes the tracks to a CSV file alongside.
#
#   rtsp-serve.sh [INPUT]
#
#   INPUT        a video file (default: a sample video), a camera (/dev/videoN) or an RTSP
#                URL (rtsp://...); SOURCE="launch fragment" instead, e.g. a test source
#   ADDRESS      address to listen on (default 127.0.0.1; 0.0.0.0: all interfaces, so
#                other machines can open the stream)
#   PORT         RTSP port (default 8554; 0: a free one)
#   MOUNT        path of the stream (default /taptr)
#   TRACKS       the tracks CSV (default ./<input name>.tracks.csv; "none": no CSV)
#   DROP         1: a leaky queue before taptr drops the frames inference cannot keep up
#                with (default 1 for a camera or an RTSP input, 0 for a file or SOURCE)
#   CAMERA_CAPS  size and rate asked of a camera (default: video/x-raw,width=640,height=480)
#   LATENCY, TRANSPORT  rtspsrc's settings for an RTSP input (see common.sh)
#   BITRATE      H.264 bit rate in kbit/s (default 2048)
#   KEY_INT      frames between key frames (default 30): how soon a client that joins
#                late gets a picture
# LATENCY_MODE defaults to final for a file, low-latency for a camera or an
# RTSP input; THREADS to the cores - 1 (one core for decoding and encoding).
# Other settings (MODEL, POINTS, GRID, ...): see common.sh.
#
# The URL to open is printed on stdout once the server listens, e.g.
# "rtsp://127.0.0.1:8554/taptr" (open it with any RTSP player, or
# rtsp-track.sh). The tracking pipeline starts when the first client comes and
# is shared by all clients; it stops when the last one leaves, and the next
# client starts it again (a file plays from its beginning, and the tracks CSV
# is written again). A file plays once, at its own frame rate: its end ends the
# stream. The server runs until Ctrl-C, then prints "wrote TRACKS".
set -euo pipefail
USAGE="rtsp-serve.sh [FILE | /dev/videoN | rtsp://URL]"
# One core is left to decoding (and encoding): THREADS defaults to the cores - 1.
: "${THREADS:=$(($(nproc) > 1 ? $(nproc) - 1 : 1))}"
# shellcheck source=pipelines/common.sh
. "$(dirname "$0")/common.sh"

in=${1:-${INPUT:-}}
: "${ADDRESS:=127.0.0.1}"
: "${PORT:=8554}"
: "${MOUNT:=/taptr}"
: "${CAMERA_CAPS:=video/x-raw,width=640,height=480}"
: "${BITRATE:=2048}"
: "${KEY_INT:=30}"
[[ $PORT =~ ^[0-9]+$ ]] && [ "$PORT" -le 65535 ] || die "PORT is a port number (0: a free one), not \"$PORT\""
[[ $BITRATE =~ ^[1-9][0-9]*$ ]] || die "BITRATE is kbit/s, a whole number, not \"$BITRATE\""
[[ $KEY_INT =~ ^[1-9][0-9]*$ ]] || die "KEY_INT is a number of frames, not \"$KEY_INT\""

live=0
if [ -n "${SOURCE:-}" ]; then
  # shellcheck disable=SC2206  # a launch fragment: words on purpose
  SRC=($SOURCE)
  name=rtsp-serve
elif [[ $in =~ ^rtsp[stu]?:// ]]; then
  rtsp_source "$in"
  live=1
  name=rtsp-serve
elif [[ $in == /dev/video* ]]; then
  [ -r "$in" ] || die "cannot open the camera $in"
  SRC=(v4l2src "device=$in" ! videoconvert ! videoscale ! "$CAMERA_CAPS")
  live=1
  name=$(basename "$in")
else
  [ -n "$in" ] || in=$(default_input)
  [ -r "$in" ] || die "cannot read $in"
  SRC=(filesrc "location=$in" ! decodebin)
  name=$(stem "$in")
fi
: "${DROP:=$live}"
[[ $DROP =~ ^[01]$ ]] || die "DROP is 0 or 1, not \"$DROP\""
if [ "$live" = 1 ]; then
  : "${LATENCY_MODE:=low-latency}"
fi
: "${TRACKS:=./$name.tracks.csv}"
[ "$TRACKS" = none ] && TRACKS=""
taptr_element 8

queue=()
[ "$DROP" = 1 ] && queue=(queue max-size-buffers=2 leaky=downstream !)
# shellcheck disable=SC2206  # OVERLAY_EXTRA: words on purpose
overlay=(taptroverlay $OVERLAY_EXTRA)
# config-interval=-1: SPS/PPS with every key frame, for clients that join late.
pipeline=("${SRC[@]}" ! "${queue[@]}" videoconvert ! "${TAPTR[@]}" ! "${overlay[@]}" ! videoconvert !
  x264enc tune=zerolatency speed-preset=ultrafast "bitrate=$BITRATE" "key-int-max=$KEY_INT" !
  rtph264pay name=pay0 pt=96 config-interval=-1)

echo "+ rtsp-server.py --address $ADDRESS --port $PORT --mount $MOUNT ${pipeline[*]}" >&2
status=0
/usr/bin/python3 "$(dirname "$0")/rtsp-server.py" --address "$ADDRESS" --port "$PORT" --mount "$MOUNT" -- \
  "${pipeline[@]}" || status=$?
[ -z "$TRACKS" ] || [ ! -e "$TRACKS" ] || echo "wrote $TRACKS"
exit "$status"
