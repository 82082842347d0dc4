#!/bin/sh
# Installs the Debian packages gst-taptr needs (only those missing), then
# configures and builds in build/. Safe to run again: it only does what is
# left to do. Extra arguments go to `meson setup` on the first configure
# (e.g. -Dlibtorch=/path/to/torch -Dlib_only=true). TAPTR_TRAINING_TEXTURES=1
# also installs the photographs the training texture bank is cut from.
set -eu
cd "$(dirname "$0")"

# Core library and tools (libgloo-dev: the headers of c10d's Gloo process group, for
# data-parallel training).
packages="g++ pkg-config cmake meson ninja-build check libtorch-dev libgloo-dev libopenblas0-pthread python3-torch python3-numpy
  python3-pil python3-matplotlib"
# GStreamer plugin, point metadata (with GObject introspection), overlay and baselines (OpenCV),
# pipelines (encoders, RTP, decoders), the evaluation videos of opencv-doc and ges-launch-1.0
# (ges1.0-tools: the element under a GES timeline, tests/gst/test-ges.py).
packages="$packages libgstreamer1.0-dev libgstreamer-plugins-base1.0-dev gstreamer1.0-tools
  gstreamer1.0-plugins-base gstreamer1.0-plugins-good gstreamer1.0-plugins-ugly gstreamer1.0-libav
  gobject-introspection libgirepository1.0-dev gir1.2-gstreamer-1.0 gir1.2-gst-plugins-base-1.0
  python3-gi python3-gst-1.0 libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev
  libopencv-video-dev opencv-doc ges1.0-tools"
# RTSP pipelines and their tests (pipelines/rtsp-server.py): gst-rtsp-server through its
# introspection binding.
packages="$packages gir1.2-gst-rtsp-server-1.0"
# Real photographs for the training texture bank (tools/make-texture-bank, docs/training.md):
# only when asked for, as they are large and no test needs them.
if [ "${TAPTR_TRAINING_TEXTURES:-0}" = 1 ]; then
  # Never the evaluation's packages (tools/evaluation-photo-packages.txt) nor opencv-doc's images.
  packages="$packages mate-backgrounds plasma-workspace-wallpapers palapeli-data tuxpaint-data tuxpaint-stamps-default"
fi
# Photographs of the independent evaluation set (tools/make-independent-set, docs/evaluation.md;
# the packages of tools/evaluation-photo-packages.txt): only when asked for, no test needs them.
if [ "${TAPTR_EVALUATION_PHOTOS:-0}" = 1 ]; then
  packages="$packages lomiri-wallpapers python3-skimage"
  # the second independent set's photographs (tools/make-independent-set --set second)
  packages="$packages tuxtype-data digikam-data python-matplotlib-data python3-sklearn hugin-data scribus-template sddm-theme-maldives lxqt-themes foobillardplus-data qtbase5-examples qtdeclarative5-examples"
fi

missing=""
for p in $packages; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  echo "setup: installing$missing"
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -q
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends $missing
fi

if [ ! -f build/build.ninja ]; then
  meson setup build "$@"
fi
ninja -C build
