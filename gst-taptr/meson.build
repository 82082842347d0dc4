# The GStreamer side: libgsttaptrmeta (public point metadata, GIR) and the
# plugin libgsttaptr.so with the `taptr` and `taptroverlay` elements.
gst_req = '>= 1.20'
gst_dep = dependency('gstreamer-1.0', version : gst_req)
gst_base_dep = dependency('gstreamer-base-1.0', version : gst_req)
gst_video_dep = dependency('gstreamer-video-1.0', version : gst_req)

# Debian's per-module OpenCV packages ship no opencv4.pc: fall back to the
# libraries and headers directly.
opencv_dep = dependency('opencv4', required : false)
if not opencv_dep.found()
  opencv_libs = []
  foreach m : ['opencv_core', 'opencv_imgproc', 'opencv_imgcodecs']
    opencv_libs += cxx.find_library(m)
  endforeach
  opencv_dep = declare_dependency(dependencies : opencv_libs,
    compile_args : ['-isystem/usr/include/opencv4'])
endif

gst_plugins_install_dir = get_option('libdir') / 'gstreamer-1.0'
plugin_c_args = ['-DPACKAGE="gst-taptr"', '-DVERSION="' + meson.project_version() + '"',
  '-DGST_PACKAGE_NAME="gst-taptr"', '-DGST_PACKAGE_ORIGIN="https://github.com/gst-taptr/gst-taptr"',
  '-DGST_LICENSE="LGPL"']

subdir('meta')

# The element's classes, free of GObject boilerplate and tested on their
# own (tests/gst): the tracking session (GStreamer-free), the frame
# converter and the frame output (meta, CSV, messages).
taptr_element_core = static_library('taptr-element-core',
  'tracking_session.cpp', 'frame_converter.cpp', 'point_selection.cpp', 'tracks_csv_writer.cpp',
  'track_output.cpp',
  dependencies : [gst_dep, gst_video_dep, gsttaptrmeta_dep, libtaptr_dep],
  pic : true)
taptr_element_core_dep = declare_dependency(link_with : taptr_element_core,
  include_directories : include_directories('.'), dependencies : [gst_dep, gst_video_dep, gsttaptrmeta_dep, libtaptr_dep])

gsttaptr_plugin = library('gsttaptr',
  'plugin.cpp', 'gsttaptr.cpp', 'gsttaptroverlay.cpp', 'overlay_drawing.cpp',
  cpp_args : plugin_c_args,
  dependencies : [gst_dep, gst_base_dep, gst_video_dep, gsttaptrmeta_dep, taptr_element_core_dep, opencv_dep],
  install : true, install_dir : gst_plugins_install_dir, install_rpath : taptr_install_rpath)
