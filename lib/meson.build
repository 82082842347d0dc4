libtaptr_sources = files(
  'taptr/json.cpp',
  'taptr/safetensors.cpp',
  'taptr/atomic_file.cpp',
  'taptr/config.cpp',
  'taptr/model_file.cpp',
  'taptr/frame_preprocessing.cpp',
  'taptr/tap_clip.cpp',
  'taptr/offline_tracker.cpp',
  'taptr/online_tracker.cpp',
  'taptr/threads.cpp',
  'taptr/thread_count_tuner.cpp',
  'taptr/cpu_kernels.cpp',
  'taptr/allocator.cpp',
  'taptr/tapvid_metrics.cpp',
  'taptr/subpixel_refinement.cpp',
  'taptr/track_error_profile.cpp',
  'taptr/texture_bank.cpp',
  'taptr/procedural_texture.cpp',
  'taptr/synthetic_scene.cpp',
  'taptr/synthetic_render.cpp',
  'taptr/synthetic_video.cpp',
  'taptr/model/frozen_batch_norm.cpp',
  'taptr/model/cpu_inference.cpp',
  'taptr/model/residual_norm_cpu.cpp',
  'taptr/model/level_tokens_cpu.cpp',
  'taptr/model/max_pool_cpu.cpp',
  'taptr/model/backbone.cpp',
  'taptr/model/position_encoding.cpp',
  'taptr/model/sine_encode_cpu.cpp',
  'taptr/model/mlp.cpp',
  'taptr/model/multihead_attention.cpp',
  'taptr/model/short_attention_cpu.cpp',
  'taptr/model/long_attention_cpu.cpp',
  'taptr/model/fast_linear.cpp',
  'taptr/model/ms_deform_attn.cpp',
  'taptr/model/ms_deform_attn_cpu.cpp',
  'taptr/model/deformable_encoder.cpp',
  'taptr/model/cost_volume.cpp',
  'taptr/model/local_correlation_cpu.cpp',
  'taptr/model/point_decoder_layer.cpp',
  'taptr/model/point_decoder.cpp',
  'taptr/model/transformer.cpp',
  'taptr/model/window_schedule.cpp',
  'taptr/model/window_update.cpp',
  'taptr/model/taptr_model.cpp',
  'taptr/training/unrolled_tracker.cpp',
  'taptr/training/tracking_loss.cpp',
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
  link_whole : data_parallel_lib,
  cpp_args : model_dir_args,
  dependencies : [torch_dep, openmp_dep],
  install : true)
libtaptr_dep = declare_dependency(link_with : libtaptr, include_directories : libtaptr_inc,
  dependencies : torch_dep)
