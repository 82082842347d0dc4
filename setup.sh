#!/bin/sh
# Installs the Debian packages gst-taptr needs (only those missing), then
# configures and builds in build/. Safe to run again: it only does what is
# left to do. Extra arguments go to `meson setup` on the first configure
# (e.g. -Dlibtorch=/path/to/torch -Dlib_only=true).
set -eu
cd "$(dirname "$0")"

packages="g++ pkg-config cmake meson ninja-build check libtorch-dev libopenblas0-pthread python3-torch python3-numpy"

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
