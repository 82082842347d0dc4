#!/bin/bash
# Runs tests of test_taptr_element under valgrind memcheck (leak-check=full)
# and prints each process's summary. Slow: a test that takes a second takes
# minutes under memcheck.
#
#   tests/gst/valgrind/run-element-test.sh BUILD_DIR [TEST,TEST,...]
#
# Without a test list it runs the set recorded in docs/taptr-element.md.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../.." && pwd)
build=$(cd "${1:?usage: $0 BUILD_DIR [TESTS]}" && pwd)
tests=${2:-test_buffers_preserved,test_eos_drains,test_serialized_events_in_order,test_flush_mid_window,test_caps_change_mid_window,test_formats,test_no_points_passthrough,test_point_selection,test_edit_points_playing,test_edit_points_from_another_thread,test_tracks_csv,test_post_messages,test_allocation_query,test_invalid_properties,test_model_errors,test_latency_query}
work=$(mktemp -d)
c++ -shared -fPIC -O1 -o "$work/libhwyshim.so" "$here/hwy-timer-shim.cpp"

export GST_PLUGIN_PATH_1_0=$build/gst-taptr GST_PLUGIN_SYSTEM_PATH_1_0=/usr/lib/x86_64-linux-gnu/gstreamer-1.0
export GST_REGISTRY_1_0=$work/registry.bin LD_LIBRARY_PATH=$build/gst-taptr/meta
export TAPTR_TEST_DATA=$root/tests/data TAPTR_TEST_SCRATCH=$work
export G_SLICE=always-malloc G_DEBUG=gc-friendly CK_DEFAULT_TIMEOUT=20000 GST_CHECKS=$tests
LD_PRELOAD=$work/libhwyshim.so valgrind --tool=memcheck --leak-check=full --num-callers=40 \
  --suppressions=/usr/share/glib-2.0/valgrind/glib.supp --suppressions="$here/taptr-element.supp" \
  --log-file="$work/memcheck.%p.log" "$build/tests/gst/test_taptr_element" || status=$?
for f in "$work"/memcheck.*.log; do
  echo "== $f"
  grep -E "ERROR SUMMARY|definitely lost:|indirectly lost:|possibly lost:" "$f" || true
done
echo "logs in $work"
exit "${status:-0}"
