#!/bin/bash
# Live preview: a camera, tracked points drawn on it, in a window.
#
#   camera-preview.sh [DEVICE_PATH]
#
#   SOURCE       the source, a launch fragment (default: v4l2src device=/dev/video0)
#   CAMERA_CAPS  size and rate asked of it (default: video/x-raw,width=640,height=480)
#   SINK         where the video goes (default: autovideosink)
# LATENCY_MODE defaults to low-latency here (3 frames held instead of 7).
# A leaky queue before taptr drops camera frames when inference cannot keep
# up, so the preview stays live. Click-to-track needs an application (see
# examples/): the action signal add-point takes the pixel position.
# Other settings (MODEL, POINTS, GRID, TRACKS, ...): see common.sh.
set -euo pipefail
USAGE="camera-preview.sh [DEVICE_PATH]"
# shellcheck source=pipelines/common.sh
. "$(dirname "$0")/common.sh"

: "${SOURCE:=v4l2src device=${1:-/dev/video0}}"
: "${CAMERA_CAPS:=video/x-raw,width=640,height=480}"
: "${SINK:=autovideosink}"
: "${LATENCY_MODE:=low-latency}"
taptr_element 6

# shellcheck disable=SC2206  # launch fragments: words on purpose
src=($SOURCE)
# shellcheck disable=SC2206
sink=($SINK)
# shellcheck disable=SC2086
run -e "${src[@]}" ! videoconvert ! videoscale ! "$CAMERA_CAPS" ! queue max-size-buffers=2 leaky=downstream ! \
  "${TAPTR[@]}" ! taptroverlay $OVERLAY_EXTRA ! videoconvert ! "${sink[@]}"
[ -z "$TRACKS" ] || echo "wrote $TRACKS"
