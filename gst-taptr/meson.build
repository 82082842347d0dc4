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

gsttaptr_plugin = library('gsttaptr',
  'plugin.cpp', 'gsttaptr.cpp', 'gsttaptroverlay.cpp', 'overlay_drawing.cpp',
  'point_selection.cpp', 'tracks_csv_writer.cpp',
  cpp_args : plugin_c_args,
  dependencies : [gst_dep, gst_base_dep, gst_video_dep, gsttaptrmeta_dep, libtaptr_dep, opencv_dep],
  install : true, install_dir : gst_plugins_install_dir)
