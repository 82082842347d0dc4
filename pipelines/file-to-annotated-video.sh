#!/bin/bash
# Tracks points through a video file and writes the video with the points
# and their trails drawn on it (H.264 in MP4).
#
#   file-to-annotated-video.sh [INPUT [OUTPUT.mp4]]
#
# INPUT defaults to a sample video, OUTPUT to ./<input name>.tracked.mp4; an
# 8 x 8 grid is tracked unless POINTS, GRID or QUERY_FILE say otherwise;
# TRACKS=file.csv writes the tracks too. Other settings: see common.sh.
set -euo pipefail
USAGE="file-to-annotated-video.sh [INPUT [OUTPUT.mp4]]"
# shellcheck source=pipelines/common.sh
. "$(dirname "$0")/common.sh"

file_input_output tracked.mp4 "$@"
taptr_element 8

# shellcheck disable=SC2086  # OVERLAY_EXTRA: words on purpose
run -e filesrc "location=$in" ! decodebin ! videoconvert ! "${TAPTR[@]}" ! taptroverlay $OVERLAY_EXTRA ! \
  videoconvert ! x264enc speed-preset=faster ! mp4mux ! filesink "location=$out"
echo "wrote $out"
[ -z "$TRACKS" ] || echo "wrote $TRACKS"
