#!/bin/bash
# RTP/UDP H.264 in, tracked, RTP/UDP H.264 out. Three roles:
#
#   rtp-h264-loopback.sh send      a test stream to udp://HOST:PORT_IN
#   rtp-h264-loopback.sh relay     PORT_IN -> decode -> taptr -> taptroverlay -> encode -> HOST:PORT_OUT
#   rtp-h264-loopback.sh receive   PORT_OUT -> OUTPUT (Matroska file) or a window
#   rtp-h264-loopback.sh [all]     all three on this machine: a receiver and a relay in the
#                                  background, a sender of NUM_BUFFERS frames, then both stopped
#                                  (Ctrl-C, i.e. EOS) once the stream has gone through
#
#   HOST        where to send (default 127.0.0.1)
#   PORT_IN     port of the incoming stream (default 5000)
#   PORT_OUT    port of the tracked stream (default 5002)
#   SOURCE      sender's source (default: videotestsrc is-live=true pattern=ball)
#   SIZE        sender's frame size WxH (default 320x240), at 30 frames/s
#   NUM_BUFFERS frames to send (default: endless; 90 in "all")
#   OUTPUT      receiver's file (default: a window; ./rtp-loopback.mkv in "all")
#   SETTLE      seconds for the relay and receiver to start (default 3)
# LATENCY_MODE defaults to low-latency. Other settings: see common.sh.
set -euo pipefail
USAGE="rtp-h264-loopback.sh [all|send|relay|receive]"
# shellcheck source=pipelines/common.sh
. "$(dirname "$0")/common.sh"

role=${1:-all}
: "${HOST:=127.0.0.1}"
: "${PORT_IN:=5000}"
: "${PORT_OUT:=5002}"
: "${SOURCE:=videotestsrc is-live=true pattern=ball}"
: "${SIZE:=320x240}"
: "${SETTLE:=3}"
: "${LATENCY_MODE:=low-latency}"
rtp_caps="application/x-rtp,media=video,clock-rate=90000,encoding-name=H264,payload=96"
encode=(x264enc tune=zerolatency speed-preset=ultrafast key-int-max=15 ! rtph264pay config-interval=-1 pt=96)

send() {
  local w=${SIZE%x*} h=${SIZE#*x} n=()
  # shellcheck disable=SC2206
  local src=($SOURCE)
  [ -n "${NUM_BUFFERS:-}" ] && n=("num-buffers=$NUM_BUFFERS")
  run -e "${src[@]}" "${n[@]}" ! "video/x-raw,width=$w,height=$h,framerate=30/1" ! videoconvert ! \
    "${encode[@]}" ! udpsink "host=$HOST" "port=$PORT_IN"
}

relay() {
  taptr_element 6
  # shellcheck disable=SC2086
  run -e udpsrc "port=$PORT_IN" "caps=$rtp_caps" ! rtpjitterbuffer latency=100 ! rtph264depay ! avdec_h264 ! \
    videoconvert ! "${TAPTR[@]}" ! taptroverlay $OVERLAY_EXTRA ! videoconvert ! "${encode[@]}" ! \
    udpsink "host=$HOST" "port=$PORT_OUT"
}

receive() {
  if [ -n "${OUTPUT:-}" ]; then
    # Decoded and encoded again: storing the stream as it comes needs h264parse
    # (gst-plugins-bad), which this script does not assume.
    run -e udpsrc "port=$PORT_OUT" "caps=$rtp_caps" ! rtpjitterbuffer latency=100 ! rtph264depay ! avdec_h264 ! \
      videoconvert ! x264enc tune=zerolatency speed-preset=ultrafast ! matroskamux ! filesink "location=$OUTPUT"
  else
    run -e udpsrc "port=$PORT_OUT" "caps=$rtp_caps" ! rtpjitterbuffer latency=100 ! rtph264depay ! avdec_h264 ! \
      videoconvert ! autovideosink
  fi
}

# Ctrl-C makes gst-launch -e send EOS and finish its files; wait for it
# (and end it after 30 s if the EOS does not get through).
stop() {
  local _
  kill -INT "$1" 2>/dev/null || true
  for _ in $(seq 300); do
    kill -0 "$1" 2>/dev/null || break
    sleep 0.1
  done
  kill -TERM "$1" 2>/dev/null || true
  wait "$1" || true
}

case $role in
  send) send ;;
  relay) relay ;;
  receive) receive ;;
  all)
    : "${OUTPUT:=./rtp-loopback.mkv}"
    : "${NUM_BUFFERS:=90}"
    # exec: the background job is gst-launch itself, which gets the Ctrl-C.
    RUN_EXEC=1 receive & receiver=$!
    RUN_EXEC=1 relay & relayer=$!
    trap 'kill "$receiver" "$relayer" 2>/dev/null || true' EXIT
    sleep "$SETTLE"
    send
    sleep 1
    stop "$relayer"
    sleep 0.5
    stop "$receiver"
    trap - EXIT
    echo "wrote $OUTPUT"
    [ -z "$TRACKS" ] || echo "wrote $TRACKS"
    ;;
  *) die "unknown role $role; usage: $USAGE" ;;
esac
