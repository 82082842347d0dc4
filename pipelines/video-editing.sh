#!/bin/bash
# The video-editing case: tracks a grid of points over a region of the first
# frame and fills the region, as it moves and deforms, with a colour or an
# image (taptroverlay mode=edit: the Delaunay triangulation of the points).
#
#   video-editing.sh [INPUT [OUTPUT.mp4]]
#
#   GRID_REGION  "x,y,w,h" in pixels of the first frame (default: the
#                centre quarter of the frame)
#   GRID         points per side of the grid (default 10)
#   FILL_IMAGE   image to paste over the region (default: a colour)
#   FILL_COLOR   ARGB colour, e.g. 0x8000ff00 (default: the overlay's)
# INPUT defaults to a sample video, OUTPUT to ./<input name>.edited.mp4.
# Other settings: see common.sh.
set -euo pipefail
USAGE="video-editing.sh [INPUT [OUTPUT.mp4]]"
# shellcheck source=pipelines/common.sh
. "$(dirname "$0")/common.sh"

file_input_output edited.mp4 "$@"

if [ -z "$GRID_REGION" ]; then
  # The centre quarter of the frame, from the file's own size.
  caps=$("$GST_LAUNCH" -v filesrc "location=$in" ! decodebin ! videoconvert ! fakesink num-buffers=1 2>/dev/null |
    grep -m 1 'GstFakeSink.*caps = video/x-raw' || true)
  w=$(echo "$caps" | sed -n 's/.*width=(int)\([0-9]*\).*/\1/p')
  h=$(echo "$caps" | sed -n 's/.*height=(int)\([0-9]*\).*/\1/p')
  [ -n "$w" ] && [ -n "$h" ] || die "cannot read the frame size of $in; set GRID_REGION=x,y,w,h"
  GRID_REGION="$((w / 4)),$((h / 4)),$((w / 2)),$((h / 2))"
fi
: "${GRID:=10}"
taptr_element "$GRID"

overlay=(taptroverlay mode=edit)
[ -n "${FILL_IMAGE:-}" ] && overlay+=("fill-image=$FILL_IMAGE")
[ -n "${FILL_COLOR:-}" ] && overlay+=("fill-color=$FILL_COLOR")
# shellcheck disable=SC2206
overlay+=($OVERLAY_EXTRA)

echo "region $GRID_REGION, ${GRID}x${GRID} points" >&2
run -e filesrc "location=$in" ! decodebin ! videoconvert ! "${TAPTR[@]}" ! "${overlay[@]}" ! \
  videoconvert ! x264enc speed-preset=faster ! mp4mux ! filesink "location=$out"
echo "wrote $out"
[ -z "$TRACKS" ] || echo "wrote $TRACKS"
