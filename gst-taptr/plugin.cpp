// The gst-taptr plugin: point tracking (TAPTR) and its overlay.
#include <gst/gst.h>

#include "gsttaptr.h"
#include "gsttaptroverlay.h"
#include "taptr/runtime/cpu_kernels.h"

static gboolean plugin_init(GstPlugin* plugin) {
  // It sets an environment variable: here, as the plugin loads, rather than
  // when an element starts while other threads may read the environment.
  // Before the first tensor work in the process (see taptr/runtime/cpu_kernels.h).
  taptr::prefer_avx512_kernels();
  gboolean ok = FALSE;
  ok |= GST_ELEMENT_REGISTER(taptr, plugin);
  ok |= GST_ELEMENT_REGISTER(taptroverlay, plugin);
  return ok;
}

GST_PLUGIN_DEFINE(GST_VERSION_MAJOR, GST_VERSION_MINOR, taptr,
                  "Track any point (TAPTR) and draw the tracked points", plugin_init, VERSION, GST_LICENSE,
                  GST_PACKAGE_NAME, GST_PACKAGE_ORIGIN)
