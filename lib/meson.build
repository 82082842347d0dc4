# libtaptr: the tracker (what the plugin and taptr-track load), LibTorch only.
libtaptr_sources = files(
  'taptr/runtime/threads.cpp',
  'taptr/runtime/cpu_kernels.cpp',
  'taptr/runtime/allocator.cpp',
  'taptr/runtime/training_kernels.cpp',

  'taptr/io/json.cpp',
  'taptr/io/safetensors.cpp',
  'taptr/io/atomic_file.cpp',
  'taptr/io/config.cpp',
  'taptr/io/model_file.cpp',
  'taptr/io/tap_clip.cpp',

  'taptr/model/kernels/cpu_inference.cpp',
  'taptr/model/kernels/residual_norm_cpu.cpp',
  'taptr/model/kernels/level_tokens_cpu.cpp',
  'taptr/model/kernels/max_pool_cpu.cpp',
  'taptr/model/kernels/sine_encode_cpu.cpp',
  'taptr/model/kernels/short_attention_cpu.cpp',
  'taptr/model/kernels/long_attention_cpu.cpp',
  'taptr/model/kernels/fast_linear.cpp',
  'taptr/model/kernels/ms_deform_attn_cpu.cpp',
  'taptr/model/kernels/local_correlation_cpu.cpp',

  'taptr/model/frozen_batch_norm.cpp',
  'taptr/model/backbone.cpp',
  'taptr/model/position_encoding.cpp',
  'taptr/model/mlp.cpp',
  'taptr/model/multihead_attention.cpp',
  'taptr/model/ms_deform_attn.cpp',
  'taptr/model/deformable_encoder.cpp',
  'taptr/model/cost_volume.cpp',
  'taptr/model/point_decoder_layer.cpp',
  'taptr/model/point_decoder.cpp',
  'taptr/model/transformer.cpp',
  'taptr/model/window_schedule.cpp',
  'taptr/model/window_update.cpp',
  'taptr/model/taptr_model.cpp',

  'taptr/tracking/frame_preprocessing.cpp',
  'taptr/tracking/offline_tracker.cpp',
  'taptr/tracking/online_tracker.cpp',
  'taptr/tracking/thread_count_tuner.cpp',
  'taptr/tracking/late_query_motion.cpp',
  'taptr/tracking/neighbour_motion.cpp',
  'taptr/tracking/patch_similarity.cpp',
  'taptr/tracking/reacquisition.cpp',
  'taptr/tracking/visibility_check.cpp',
  'taptr/tracking/subpixel_refinement.cpp',
)

# libtaptr-train: synthetic clips, evaluation and training, on top of libtaptr.
libtaptr_train_sources = files(
  'taptr/synthetic/texture_bank.cpp',
  'taptr/synthetic/procedural_texture.cpp',
  'taptr/synthetic/scene.cpp',
  'taptr/synthetic/render.cpp',
  'taptr/synthetic/video.cpp',

  'taptr/evaluation/tapvid_metrics.cpp',
  'taptr/evaluation/track_error_profile.cpp',

  'taptr/training/unrolled_tracker.cpp',
  'taptr/training/tracking_loss.cpp',
  'taptr/training/matching_cross_entropy.cpp',
  'taptr/training/model_init.cpp',
  'taptr/training/decoder_growth.cpp',
  'taptr/training/training_augmentation.cpp',
  'taptr/training/trainer.cpp',
  'taptr/training/cost_volume_check.cpp',
)

libtaptr_inc = include_directories('.')
model_dir_args = [
  '-DTAPTR_DEFAULT_MODEL_NAME="' + default_model_name + '"',
  '-DTAPTR_INSTALLED_MODEL_DIR="' + get_option('prefix') / get_option('datadir') / 'gst-taptr' / 'models' + '"',
  '-DTAPTR_SOURCE_MODEL_DIR="' + meson.project_source_root() / 'models' + '"',
]
# Data-parallel training needs the headers of c10d's Gloo process group
# (Debian: libgloo-dev; LibTorch itself carries the library), and for CUDA
# tensors NCCL's. Without them taptr-train runs one process only.
data_parallel_args = []
if cxx.has_header('gloo/config.h', dependencies : torch_dep)
  data_parallel_args += ['-DTAPTR_HAVE_GLOO', '-DUSE_C10D_GLOO']
  if cxx.find_library('torch_cuda', dirs : [torch_libdir], required : false).found() and \
     cxx.has_header('nccl.h', dependencies : torch_dep)
    data_parallel_args += ['-DTAPTR_HAVE_NCCL', '-DUSE_C10D_NCCL']
  endif
else
  warning('No gloo/config.h (Debian: libgloo-dev): taptr-train will run one process only')
endif
data_parallel_available = data_parallel_args.length() > 0
# To quiet c10d's own log lines where LibTorch logs through glog (Debian).
glog_dep = dependency('libglog', required : false)
if glog_dep.found()
  data_parallel_args += '-DTAPTR_HAVE_GLOG'
endif
# Only this file sees the defines (they change no other code).
data_parallel_lib = static_library('taptr-data-parallel', 'taptr/training/data_parallel.cpp',
  include_directories : libtaptr_inc,
  cpp_args : data_parallel_args,
  dependencies : [torch_dep, glog_dep],
  pic : true)

libtaptr = library('taptr', libtaptr_sources,
  include_directories : libtaptr_inc,
  cpp_args : model_dir_args,
  dependencies : [torch_dep, openmp_dep],
  install : true)
libtaptr_dep = declare_dependency(link_with : libtaptr, include_directories : libtaptr_inc,
  dependencies : torch_dep)

libtaptr_train = library('taptr-train', libtaptr_train_sources,
  include_directories : libtaptr_inc,
  link_whole : data_parallel_lib,
  link_with : libtaptr,
  dependencies : [torch_dep, openmp_dep],
  install : true, install_rpath : taptr_install_rpath)
libtaptr_train_dep = declare_dependency(link_with : [libtaptr_train, libtaptr],
  include_directories : libtaptr_inc, dependencies : torch_dep)
