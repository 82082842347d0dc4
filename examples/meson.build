# Examples: apps that read the points taptr attaches to buffers.
print_points = executable('print-points', 'print-points.c',
  dependencies : [dependency('gstreamer-app-1.0', version : gst_req), gsttaptrmeta_dep])
