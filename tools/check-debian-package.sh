#!/bin/bash
# Builds the Debian packages of gst-taptr (debian/) and checks them on this
# machine, one step after the other, each printed as "== STEP" and ending in
# "ok: ..." or "FAIL: ..." (the script then stops, exit status 1):
#
#   1. the packaging tools (dpkg-dev, debhelper) and the build dependencies of
#      debian/control are installed where missing (apt-get);
#   2. dpkg-buildpackage -us -uc -b, on a copy of the working tree (its tracked and
#      untracked, not ignored files), so the tree itself gets no build output; the
#      copy is removed once built;
#   3. the two packages are installed (apt-get, which adds their dependencies);
#   4. with no GStreamer environment variable and a fresh registry, gst-inspect-1.0
#      finds taptr and taptroverlay in the system plugin directory, a pipeline
#      tracks points with the installed default model (model=default), taptr-track
#      runs, and the -dev package's header, pkg-config file, GIR and typelib work
#      (a C program is compiled against it, Python loads GstTaptr-1.0);
#   5. the packages are purged; every file they installed is gone, so are their
#      directories (but those other packages own), and gst-inspect-1.0 no longer
#      finds taptr.
#
#   tools/check-debian-package.sh [OUTDIR]
#
# OUTDIR keeps the .deb files and the build log (default: a temporary
# directory, removed at the end). KEEP_INSTALLED=1 leaves the packages
# installed (step 5 is skipped). DEBS=DIR checks the .deb files of an earlier
# run kept in DIR instead of building them (steps 1 and 2 are skipped). Needs root or sudo. Whatever happens, the
# packages are purged at the end unless KEEP_INSTALLED=1; the tools and build
# dependencies it installed stay. It refuses to run when a gst-taptr package is
# installed already. The build takes as long as a build of the project.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
packages=(gstreamer1.0-taptr gstreamer1.0-taptr-dev)
sudo=""
[ "$(id -u)" -eq 0 ] || sudo="sudo"

step() {
  echo
  echo "== $*"
}
ok() {
  echo "ok: $*"
}
die() {
  echo "FAIL: $*" >&2
  exit 1
}
installed() {
  dpkg-query -W -f='${Status}' "$1" 2> /dev/null | grep -q "install ok installed"
}

work=$(mktemp -d /tmp/check-debian-package.XXXXXX)
keep=${1:-}
purge_on_exit=0
cleanup() {
  local status=$?
  if [ "$purge_on_exit" = 1 ] && [ "${KEEP_INSTALLED:-0}" != 1 ]; then
    echo "(purging ${packages[*]})" >&2
    DEBIAN_FRONTEND=noninteractive $sudo apt-get purge -y -q "${packages[@]}" > /dev/null 2>&1 || true
  fi
  if [ -n "$keep" ]; then
    mkdir -p "$keep"
    cp "$work"/*.deb "$work"/build.log "$keep"/ 2> /dev/null || true
    echo "(kept the packages and build.log in $keep)" >&2
  fi
  rm -rf "$work"
  exit "$status"
}
trap cleanup EXIT

for p in "${packages[@]}"; do
  ! installed "$p" || die "$p is installed already: remove it first (apt-get purge ${packages[*]})"
done

if [ -n "${DEBS:-}" ]; then
  for p in "${packages[@]}"; do
    cp "$DEBS/${p}_"*.deb "$work/" 2> /dev/null || die "DEBS=$DEBS has no ${p}_*.deb"
  done
  step "1, 2. not built: the packages of $DEBS ($(cd "$DEBS" && ls -l --time-style=+%F\ %T "${packages[0]}_"*.deb | awk '{ print $6, $7 }'))"
else
step "1. packaging tools and build dependencies"
missing=()
for p in dpkg-dev debhelper; do
  installed "$p" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing ${missing[*]}"
  $sudo apt-get update -q > /dev/null
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends "${missing[@]}" > "$work/apt.log" 2>&1 ||
    { tail -20 "$work/apt.log" >&2; die "apt-get install ${missing[*]}"; }
fi
mkdir "$work/src"
(cd "$root" && git ls-files -z --cached --others --exclude-standard |
  while IFS= read -r -d '' f; do [ ! -e "$f" ] || printf '%s\0' "$f"; done | tar --null -T - -cf -) | tar -xf - -C "$work/src"
[ -f "$work/src/debian/control" ] || die "no debian/control in the copy of $root"
if ! (cd "$work/src" && dpkg-checkbuilddeps > "$work/builddeps.log" 2>&1); then
  echo "installing the build dependencies: $(sed -n 's/.*Unmet build dependencies: //p' "$work/builddeps.log")"
  (cd "$work/src" && DEBIAN_FRONTEND=noninteractive $sudo apt-get build-dep -y -q --no-install-recommends ./ \
    > "$work/apt.log" 2>&1) || { tail -20 "$work/apt.log" >&2; die "apt-get build-dep"; }
fi
(cd "$work/src" && dpkg-checkbuilddeps) || die "build dependencies still missing"
ok "dpkg-buildpackage $(dpkg-query -W -f='${Version}' dpkg-dev), debhelper $(dpkg-query -W -f='${Version}' debhelper); build dependencies met"

step "2. dpkg-buildpackage -us -uc -b (log: build.log)"
start=$(date +%s)
jobs=$(nproc)
if ! (cd "$work/src" && DEB_BUILD_OPTIONS="parallel=$jobs" dpkg-buildpackage -us -uc -b > "$work/build.log" 2>&1); then
  tail -40 "$work/build.log" >&2
  die "dpkg-buildpackage failed (the end of its log is above)"
fi
ok "built in $(($(date +%s) - start)) s"
# The build also compiles in its source tree's models/ as a fallback for model=default:
# gone, only the installed model can be found.
rm -rf "$work/src"
fi
for p in "${packages[@]}"; do
  deb=$(ls "$work/${p}_"*.deb 2> /dev/null | head -n 1)
  [ -n "$deb" ] || die "no ${p}_*.deb"
  echo "$(basename "$deb"): $(du -h "$deb" | cut -f1), $(dpkg-deb -c "$deb" | grep -vc '/$') files"
done
dpkg-deb -c "$work"/gstreamer1.0-taptr_*.deb | awk '{ print $6 }' | grep -E 'gstreamer-1.0/libgsttaptr.so$|/models/taptr-default.safetensors$|bin/taptr-track$' ||
  die "the plugin package lacks the plugin, the default model or taptr-track"
dpkg-deb -c "$work"/gstreamer1.0-taptr-dev_*.deb | awk '{ print $6 }' | grep -E 'gsttaptrmeta.h$|gsttaptrmeta-1.0.pc$|GstTaptr-1.0.gir$' ||
  die "the -dev package lacks the header, the pkg-config file or the GIR"
ok "the plugin, the default model and the tools in gstreamer1.0-taptr; header, pkg-config file and GIR in gstreamer1.0-taptr-dev"

step "3. install"
purge_on_exit=1
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends \
  "$work"/gstreamer1.0-taptr_*.deb "$work"/gstreamer1.0-taptr-dev_*.deb > "$work/apt.log" 2>&1 ||
  { tail -20 "$work/apt.log" >&2; die "apt-get install of the packages"; }
for p in "${packages[@]}"; do
  installed "$p" || die "$p is not installed"
  dpkg -L "$p" > "$work/$p.files"
done
ok "installed $(for p in "${packages[@]}"; do echo -n "$p $(dpkg-query -W -f='${Version}' "$p") "; done)"

step "4. found and working with no environment variable"
# A clean environment: no GST_PLUGIN_PATH, LD_LIBRARY_PATH, GI_TYPELIB_PATH..., and a
# registry of its own (HOME), so nothing found before counts.
mkdir -p "$work/home" "$work/run"
clean=(env -i "PATH=/usr/sbin:/usr/bin:/sbin:/bin" "HOME=$work/home" LANG=C.UTF-8)
"${clean[@]}" gst-inspect-1.0 taptr > "$work/inspect.txt" 2>&1 || { cat "$work/inspect.txt" >&2; die "gst-inspect-1.0 taptr"; }
plugin_file=$(sed -n 's/^ *Filename *//p' "$work/inspect.txt")
echo "gst-inspect-1.0 taptr: plugin $(sed -n 's/^ *Version *//p' "$work/inspect.txt" | head -n 1), $plugin_file"
# The system plugin directory (/lib is /usr/lib on a merged-/usr system).
[[ $plugin_file =~ ^(/usr)?/lib/[^/]+/gstreamer-1.0/libgsttaptr.so$ ]] || die "taptr found elsewhere: $plugin_file"
"${clean[@]}" gst-inspect-1.0 taptroverlay > /dev/null 2>&1 || die "gst-inspect-1.0 taptroverlay"
ok "gst-inspect-1.0 finds taptr and taptroverlay"
(cd "$work/run" && "${clean[@]}" gst-launch-1.0 -q videotestsrc pattern=ball num-buffers=12 ! \
  video/x-raw,width=96,height=64,framerate=15/1 ! taptr model=default device=cpu threads=1 grid-size=2 \
  tracks-location=tracks.csv ! taptroverlay ! fakesink > launch.log 2>&1) ||
  { cat "$work/run/launch.log" >&2; die "a pipeline with the installed plugin and default model"; }
rows=$(($(wc -l < "$work/run/tracks.csv") - 1))
[ "$rows" = 48 ] || die "tracks.csv has $rows rows, expected 12 frames x 4 points = 48"
ok "gst-launch-1.0 ... taptr model=default grid-size=2 ...: 12 frames x 4 points tracked ($(sed -n 2p "$work/run/tracks.csv"))"
"${clean[@]}" taptr-track --help > "$work/track-help.txt" 2>&1 || { head "$work/track-help.txt" >&2; die "taptr-track --help"; }
ok "taptr-track --help: $(head -n 1 "$work/track-help.txt")"
cat > "$work/run/meta.c" << 'EOF'
#include <gst/taptr/gsttaptrmeta.h>
int main(int argc, char** argv) {
  gst_init(&argc, &argv);
  GstBuffer* buffer = gst_buffer_new();
  GstTaptrPointsMeta* meta = gst_buffer_add_taptr_points_meta(buffer, 96, 64, 3);
  gst_taptr_points_meta_add_point_values(meta, 7, 1.5f, 2.5f, TRUE, 0.9f, GST_TAPTR_POINT_STATUS_TRACKING);
  GstTaptrPoint point;
  int ok = gst_taptr_points_meta_find_point(gst_buffer_get_taptr_points_meta(buffer), 7, &point) && point.x == 1.5f;
  gst_buffer_unref(buffer);
  return ok ? 0 : 1;
}
EOF
# shellcheck disable=SC2046  # pkg-config's flags: words on purpose
(cd "$work/run" && "${clean[@]}" cc meta.c -o meta $(pkg-config --cflags --libs gsttaptrmeta-1.0) && "${clean[@]}" ./meta) ||
  die "a C program against gsttaptrmeta-1.0 (pkg-config --cflags --libs: $(pkg-config --cflags --libs gsttaptrmeta-1.0 2>&1))"
ok "cc \$(pkg-config --cflags --libs gsttaptrmeta-1.0): $(pkg-config --libs gsttaptrmeta-1.0); it runs"
gir=$(grep 'GstTaptr-1.0.gir$' "$work/gstreamer1.0-taptr-dev.files")
[ -r "$gir" ] || die "no GstTaptr-1.0.gir"
"${clean[@]}" /usr/bin/python3 -c 'import gi; gi.require_version("Gst", "1.0"); gi.require_version("GstTaptr", "1.0")
from gi.repository import Gst, GstTaptr; Gst.init(None); b = Gst.Buffer.new()
GstTaptr.buffer_add_taptr_points_meta(b, 96, 64, 3).add_point_values(7, 1.5, 2.5, True, 0.9, GstTaptr.PointStatus.TRACKING)
print(GstTaptr.buffer_get_taptr_points_meta(b).get_n_points())' > "$work/python.txt" 2>&1 &&
  [ "$(cat "$work/python.txt")" = 1 ] ||
  { cat "$work/python.txt" >&2; die "Python: GstTaptr-1.0 from the installed typelib"; }
ok "$gir; Python loads GstTaptr-1.0 from $(grep 'GstTaptr-1.0.typelib$' "$work/gstreamer1.0-taptr.files")"

if [ "${KEEP_INSTALLED:-0}" = 1 ]; then
  purge_on_exit=0
  step "5. skipped (KEEP_INSTALLED=1): the packages stay installed"
  exit 0
fi

step "5. purge: nothing left"
DEBIAN_FRONTEND=noninteractive $sudo apt-get purge -y -q "${packages[@]}" > "$work/apt.log" 2>&1 ||
  { tail -20 "$work/apt.log" >&2; die "apt-get purge"; }
purge_on_exit=0
for p in "${packages[@]}"; do
  ! dpkg-query -W -f='${Status}' "$p" 2> /dev/null | grep -qv "not-installed" || die "$p is still known to dpkg: $(dpkg-query -W -f='${Status}' "$p")"
done
left=0
checked=0
while read -r path; do
  [ "$path" = /. ] && continue
  checked=$((checked + 1))
  if [ -d "$path" ] && [ ! -L "$path" ]; then
    # A directory may stay if another package owns it too.
    dpkg -S "$path" > /dev/null 2>&1 || { echo "left: directory $path" >&2; left=$((left + 1)); }
  elif [ -e "$path" ] || [ -L "$path" ]; then
    echo "left: $path" >&2
    left=$((left + 1))
  fi
done < <(cat "$work"/*.files | sort -u)
[ "$left" = 0 ] || die "$left of the $checked paths the packages installed are still there"
rm -rf "$work/home/.cache"
if "${clean[@]}" gst-inspect-1.0 taptr > "$work/inspect-after.txt" 2>&1; then
  die "gst-inspect-1.0 still finds taptr: $(sed -n 's/^ *Filename *//p' "$work/inspect-after.txt")"
fi
ok "all $checked paths gone (directories other packages own excepted); gst-inspect-1.0 taptr: $(head -n 1 "$work/inspect-after.txt")"
echo
echo "all steps passed"
