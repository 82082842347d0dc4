#!/bin/bash
# Tracks points live on an RTSP stream (an IP camera, a media server,
# rtsp-serve.sh) and writes the tracks to a CSV file and/or the annotated
# video to a file.
#
#   rtsp-track.sh URL [OUTPUT]
#
#   URL        rtsp://[USER:PASSWORD@]HOST[:PORT]/PATH
#   OUTPUT     the annotated video (H.264): NAME.mkv (Matroska, readable even when the run is
#              cut short) or NAME.mp4 (finished only at an end of stream or Ctrl-C); default: none
#   TRACKS     the tracks CSV (default ./<last part of the URL path>.tracks.csv; "none": no CSV)
#   LATENCY    rtspsrc's jitter buffer in ms (default 200): how long it waits for late and
#              reordered packets
#   TRANSPORT  rtspsrc's protocols: udp, tcp, udp+tcp, ... (default: rtspsrc's own, UDP first,
#              then TCP when no data came over UDP for 5 s)
#   FRAMES     stop after N frames have been tracked (default: at the end of the stream, or Ctrl-C)
#   DROP       1 (default): a leaky queue before taptr drops the decoded frames inference cannot
#              keep up with, so tracking stays live; 0: every frame is tracked, falling behind
#   RECONNECT  SECONDS: when the stream ends other than by Ctrl-C (server gone or restarted,
#              network cut), open it again after SECONDS, until Ctrl-C. Each connection is a new
#              stream for taptr (ids and frame numbers start again) and writes files of its own:
#              NAME-2.csv, OUTPUT-2.mkv, ... (a try that got no frame leaves none). Not with FRAMES.
# LATENCY_MODE defaults to low-latency (3 frames held instead of 7), THREADS
# to the cores - 1 (one core for decoding: on 2 cores, 1 thread kept up with a
# 10 frames/s stream where 2 dropped half of it, docs/pipelines.md). Other
# settings (MODEL, POINTS, GRID, ...): see common.sh. One line "wrote FILE"
# per file written goes to stdout.
#
# rtspsrc does not re-open a stream by itself. When the server closes the
# connection, over TCP the pipeline ends with an end of stream (files are
# finished); over UDP rtspsrc tries once to reconnect and, when the server is
# gone, ends with an error (an MP4 is then unreadable: use .mkv). When the
# data stops but the connection stays (network cut, server hung), the RTP
# source times out and the pipeline ends with an end of stream, after about
# 25-30 s here. RECONNECT=SECONDS re-opens the stream in all these cases.
set -euo pipefail
USAGE="rtsp-track.sh URL [OUTPUT.mkv|OUTPUT.mp4]"
# One core is left to decoding (and encoding): THREADS defaults to the cores - 1.
: "${THREADS:=$(($(nproc) > 1 ? $(nproc) - 1 : 1))}"
# shellcheck source=pipelines/common.sh
. "$(dirname "$0")/common.sh"

url=${1:-${URL:-}}
[ -n "$url" ] || die "no RTSP URL given; usage: $USAGE"
rtsp_source "$url"
out=${2:-${OUTPUT:-}}
case $out in
  "" | *.mkv | *.mp4) ;;
  *) die "OUTPUT must end in .mkv or .mp4, not \"$out\"" ;;
esac
name=${url%%\?*}
name=${name%/}
name=${name##*/}
[[ $name =~ ^[A-Za-z0-9._-]+$ ]] && [[ ! $name =~ [:@] ]] || name=rtsp
: "${TRACKS:=./$name.tracks.csv}"
[ "$TRACKS" = none ] && TRACKS=""
[ -n "$TRACKS" ] || [ -n "$out" ] || die "nothing to write: TRACKS=none and no OUTPUT; usage: $USAGE"
: "${DROP:=1}"
[[ $DROP =~ ^[01]$ ]] || die "DROP is 0 or 1, not \"$DROP\""
: "${FRAMES:=}"
[ -z "$FRAMES" ] || [[ $FRAMES =~ ^[1-9][0-9]*$ ]] || die "FRAMES is a number of frames (1 or more), not \"$FRAMES\""
: "${RECONNECT:=}"
[ -z "$RECONNECT" ] || [[ $RECONNECT =~ ^[0-9]+$ ]] || die "RECONNECT is seconds, a whole number, not \"$RECONNECT\""
[ -z "$RECONNECT" ] || [ -z "$FRAMES" ] || die "FRAMES and RECONNECT do not go together"
: "${LATENCY_MODE:=low-latency}"
tracks_base=$TRACKS

# The file of connection $2 (1: the name itself; k: NAME-k.EXT).
numbered() {
  if [ "$2" = 1 ] || [ -z "$1" ]; then
    echo "$1"
  else
    echo "${1%.*}-$2.${1##*.}"
  fi
}

# One connection: $1 = the tracks CSV, $2 = the annotated video.
track() {
  TRACKS=$1
  taptr_element 8
  local queue=() bound=() sink
  [ "$DROP" = 1 ] && queue=(queue max-size-buffers=2 leaky=downstream !)
  # identity eos-after=N lets N - 1 buffers through.
  [ -n "$FRAMES" ] && bound=(identity "eos-after=$((FRAMES + 1))" !)
  if [ -z "$2" ]; then
    sink=(fakesink sync=false)
  else
    local mux=matroskamux
    [[ $2 == *.mp4 ]] && mux=mp4mux
    # shellcheck disable=SC2206  # OVERLAY_EXTRA: words on purpose
    sink=(taptroverlay $OVERLAY_EXTRA ! videoconvert ! x264enc speed-preset=faster ! "$mux" ! filesink "location=$2")
  fi
  run -e "${SRC[@]}" ! "${queue[@]}" videoconvert ! "${bound[@]}" "${TAPTR[@]}" ! "${sink[@]}"
}

# Whether a connection got frames: rows past the header of its tracks CSV
# ($1), or else a frame in its video ($2).
got_frames() {
  if [ -n "$1" ]; then
    [ "$(wc -l < "$1" 2> /dev/null || echo 0)" -gt 1 ]
  else
    [ -s "$2" ] && "$GST_LAUNCH" -v filesrc "location=$2" ! decodebin ! fakesink num-buffers=1 silent=false 2>&1 |
      grep -q chain
  fi
}

interrupted=0
trap 'interrupted=1' INT
connection=1
while :; do
  csv=$(numbered "$tracks_base" "$connection")
  video=$(numbered "$out" "$connection")
  status=0
  track "$csv" "$video" || status=$?
  if [ -z "$RECONNECT" ] || [ "$interrupted" = 1 ]; then
    if [ "$status" = 0 ] || got_frames "$csv" "$video"; then
      [ -z "$video" ] || echo "wrote $video"
      [ -z "$csv" ] || echo "wrote $csv"
    else
      rm -f "$csv" "$video"  # the stream could not be opened: nothing was written
    fi
    exit "$status"
  fi
  if got_frames "$csv" "$video"; then
    [ -z "$video" ] || echo "wrote $video"
    [ -z "$csv" ] || echo "wrote $csv"
    connection=$((connection + 1))
  else
    rm -f "$csv" "$video"
  fi
  echo "rtsp-track.sh: the stream ended (status $status); opening it again in $RECONNECT s (Ctrl-C stops)" >&2
  sleep "$RECONNECT" || true
  [ "$interrupted" = 0 ] || exit 0
done
