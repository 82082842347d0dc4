taptr_track = executable('taptr-track', 'taptr-track.cpp',
  dependencies : libtaptr_dep, install : true)
taptr_bench = executable('taptr-bench', 'taptr-bench.cpp',
  dependencies : libtaptr_dep, install : true)
taptr_eval = executable('taptr-eval', 'taptr-eval.cpp',
  dependencies : libtaptr_dep, install : true)
install_data('convert-official-checkpoint', install_dir : get_option('bindir'), install_mode : 'rwxr-xr-x')
