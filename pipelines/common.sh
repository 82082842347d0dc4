# shellcheck shell=bash
# Settings shared by the pipeline scripts (sourced by them; bash).
#
#   MODEL         taptr model: a .safetensors file or "default" (default: default)
#   DEVICE        cpu, cuda, cuda:N or auto (default: auto)
#   THREADS       CPU threads, 0 = all cores (default: 0)
#   INPUT_SIZE    model input size in pixels, 0 = the model's own (default: 0)
#   LATENCY_MODE  final or low-latency (default: per script)
#   POINTS        points "x,y;x,y;..." or "t:x,y;..." (pixels of the first frame)
#   GRID          N: track an N x N grid (default: per script, when POINTS and QUERY_FILE are unset)
#   GRID_REGION   "x,y,w,h": the rectangle the grid covers (default: the whole frame)
#   QUERY_FILE    CSV of "t,x,y" points
#   TRACKS        also write the tracks to this CSV file
#   TAPTR_EXTRA   more taptr properties, e.g. "visibility-threshold=0.6"
#   OVERLAY_EXTRA more taptroverlay properties, e.g. "trail-length=30"
#   GST_LAUNCH    the launcher (default: gst-launch-1.0)

# Run from a source checkout: use the plugin of its build/ tree.
_taptr_build=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/build
if [ -r "$_taptr_build/gst-taptr/libgsttaptr.so" ]; then
  export GST_PLUGIN_PATH="$_taptr_build/gst-taptr${GST_PLUGIN_PATH:+:$GST_PLUGIN_PATH}"
fi

: "${GST_LAUNCH:=gst-launch-1.0}"
: "${MODEL:=default}"
: "${DEVICE:=auto}"
: "${THREADS:=0}"
: "${INPUT_SIZE:=0}"
: "${POINTS:=}"
: "${GRID_REGION:=}"
: "${QUERY_FILE:=}"
: "${TRACKS:=}"
: "${TAPTR_EXTRA:=}"
: "${OVERLAY_EXTRA:=}"

die() {
  echo "$(basename "$0"): $*" >&2
  exit 1
}

# A sample video to run on when no input is given.
default_input() {
  local f
  for f in /usr/share/doc/opencv-doc/examples/data/vtest.avi /usr/share/opencv4/samples/data/vtest.avi; do
    if [ -r "$f" ]; then
      echo "$f"
      return
    fi
  done
  die "no input file given (and no sample video found); usage: $USAGE"
}

# in and out: the input file (the first argument, INPUT or a sample video;
# readable) and the output file (the second argument, OUTPUT or
# ./<input name>.$1) of a script that reads a video file. $1 = the output's
# suffix, then the script's arguments.
file_input_output() {
  local suffix=$1
  shift
  in=${1:-${INPUT:-}}
  [ -n "$in" ] || in=$(default_input)
  [ -r "$in" ] || die "cannot read $in"
  # shellcheck disable=SC2034  # out: for the script
  out=${2:-${OUTPUT:-./$(stem "$in").$suffix}}
}

# TAPTR=(taptr prop=value ...) from the settings; $1 = the default grid size
# when no points are given.
taptr_element() {
  local grid=${GRID:-}
  if [ -z "$grid" ] && [ -z "$POINTS" ] && [ -z "$QUERY_FILE" ]; then
    grid=$1
  fi
  TAPTR=(taptr "model=$MODEL" "device=$DEVICE" "threads=$THREADS" "input-size=$INPUT_SIZE"
         "latency-mode=${LATENCY_MODE:-final}")
  [ -n "$POINTS" ] && TAPTR+=("points=$POINTS")
  [ -n "$grid" ] && TAPTR+=("grid-size=$grid")
  [ -n "$GRID_REGION" ] && TAPTR+=("grid-region=$GRID_REGION")
  [ -n "$QUERY_FILE" ] && TAPTR+=("query-file=$QUERY_FILE")
  [ -n "$TRACKS" ] && TAPTR+=("tracks-location=$TRACKS")
  # shellcheck disable=SC2206  # extra properties are words on purpose
  TAPTR+=($TAPTR_EXTRA)
  return 0
}

# The file name without directory and extension.
stem() {
  local b
  b=$(basename "$1")
  echo "${b%.*}"
}

# Runs the launcher (in place of the shell with RUN_EXEC=1), its output on
# stderr: stdout is for the lines saying what was written.
run() {
  echo "+ $GST_LAUNCH $*" >&2
  if [ -n "${RUN_EXEC:-}" ]; then
    exec "$GST_LAUNCH" "$@" >&2
  fi
  "$GST_LAUNCH" "$@" >&2
}

# SRC=(rtspsrc ... ! decodebin): the video of an RTSP URL, decoded, from
#   LATENCY    rtspsrc's jitter buffer in ms (default 200)
#   TRANSPORT  rtspsrc's protocols: udp, tcp, udp+tcp, ... (default: rtspsrc's own,
#              UDP first, then TCP when no data came over UDP for 5 s)
rtsp_source() {
  case $1 in
    rtsp://* | rtsps://* | rtspt://* | rtspu://*) ;;
    *) die "not an RTSP URL: \"$1\" (rtsp://HOST[:PORT]/PATH); usage: $USAGE" ;;
  esac
  : "${LATENCY:=200}"
  [[ $LATENCY =~ ^[0-9]+$ ]] || die "LATENCY is milliseconds, a whole number, not \"$LATENCY\""
  SRC=(rtspsrc "location=$1" "latency=$LATENCY")
  if [ -n "${TRANSPORT:-}" ]; then
    [[ $TRANSPORT =~ ^(udp|udp-mcast|tcp|http|tls)(\+(udp|udp-mcast|tcp|http|tls))*$ ]] ||
      die "TRANSPORT is udp, tcp, udp-mcast, http, tls or several joined by +, not \"$TRANSPORT\""
    SRC+=("protocols=$TRANSPORT")
  fi
  # Only the video of a stream that has audio too.
  SRC+=(! "application/x-rtp,media=video" ! decodebin)
}
