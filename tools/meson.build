taptr_track = executable('taptr-track', 'taptr-track.cpp',
  dependencies : libtaptr_dep, install : true, install_rpath : taptr_install_rpath)
taptr_bench = executable('taptr-bench', 'taptr-bench.cpp',
  dependencies : libtaptr_dep, install : true, install_rpath : taptr_install_rpath)
taptr_eval = executable('taptr-eval', 'taptr-eval.cpp',
  dependencies : libtaptr_train_dep, install : true, install_rpath : taptr_install_rpath)
taptr_train = executable('taptr-train', 'taptr-train.cpp', 'rank_launcher.cpp',
  dependencies : libtaptr_train_dep, install : true, install_rpath : taptr_install_rpath)
taptr_cost_volume_check = executable('taptr-cost-volume-check', 'taptr-cost-volume-check.cpp',
  dependencies : libtaptr_train_dep, install : true, install_rpath : taptr_install_rpath)
install_data('convert-official-checkpoint', install_dir : get_option('bindir'), install_mode : 'rwxr-xr-x')

# taptr-baseline needs OpenCV (core, imgproc, video). Debian's per-module
# packages ship no opencv4.pc, so the libraries are looked up directly; when
# they are missing the tool (and its test) is skipped.
baseline_opencv_dep = dependency('opencv4', required : false)
if not baseline_opencv_dep.found()
  baseline_opencv_libs = []
  foreach m : ['opencv_core', 'opencv_imgproc', 'opencv_video']
    baseline_lib = cxx.find_library(m, required : false)
    if baseline_lib.found()
      baseline_opencv_libs += baseline_lib
    endif
  endforeach
  if baseline_opencv_libs.length() == 3 and cxx.has_header('opencv2/video/tracking.hpp', args : ['-I/usr/include/opencv4'])
    baseline_opencv_dep = declare_dependency(dependencies : baseline_opencv_libs,
      compile_args : ['-isystem/usr/include/opencv4'])
  endif
endif
opencv_found = baseline_opencv_dep.found()
if opencv_found
  taptr_baseline = executable('taptr-baseline', 'taptr-baseline.cpp',
    dependencies : [libtaptr_dep, baseline_opencv_dep], install : true, install_rpath : taptr_install_rpath)
else
  message('OpenCV (core, imgproc, video) not found: taptr-baseline is not built')
endif
install_data('tapvid-to-clips', install_dir : get_option('bindir'), install_mode : 'rwxr-xr-x')
install_data('plot-training-curve', install_dir : get_option('bindir'), install_mode : 'rwxr-xr-x')
install_data('still-point-spread', install_dir : get_option('bindir'), install_mode : 'rwxr-xr-x')
install_data('average-models', install_dir : get_option('bindir'), install_mode : 'rwxr-xr-x')
taptr_synth = executable('taptr-synth', 'taptr-synth.cpp',
  dependencies : libtaptr_train_dep, install : true, install_rpath : taptr_install_rpath)
install_data('make-texture-bank', install_dir : get_option('bindir'), install_mode : 'rwxr-xr-x')
