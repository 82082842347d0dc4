#!/bin/bash
# Tracks points through a video file and writes their tracks to a CSV file
# (frame,pts_ns,id,x,y,visible,visibility,segment,stream_time_ns), nothing else.
#
#   file-to-tracks-csv.sh [INPUT [OUTPUT.csv]]
#
# INPUT defaults to a sample video, OUTPUT to ./<input name>.tracks.csv; an
# 8 x 8 grid is tracked unless POINTS, GRID or QUERY_FILE say otherwise.
# Other settings (MODEL, DEVICE, ...): see common.sh.
set -euo pipefail
USAGE="file-to-tracks-csv.sh [INPUT [OUTPUT.csv]]"
# shellcheck source=pipelines/common.sh
. "$(dirname "$0")/common.sh"

file_input_output tracks.csv "$@"
TRACKS=$out
taptr_element 8

run -e filesrc "location=$in" ! decodebin ! videoconvert ! "${TAPTR[@]}" ! fakesink sync=false
echo "wrote $out"
