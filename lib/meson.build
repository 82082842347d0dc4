libtaptr_sources = files(
  'taptr/json.cpp',
  'taptr/safetensors.cpp',
  'taptr/config.cpp',
  'taptr/model_file.cpp',
  'taptr/frame_preprocessing.cpp',
  'taptr/tap_clip.cpp',
  'taptr/offline_tracker.cpp',
  'taptr/online_tracker.cpp',
  'taptr/threads.cpp',
  'taptr/model/frozen_batch_norm.cpp',
  'taptr/model/backbone.cpp',
  'taptr/model/position_encoding.cpp',
  'taptr/model/mlp.cpp',
  'taptr/model/multihead_attention.cpp',
  'taptr/model/ms_deform_attn.cpp',
  'taptr/model/ms_deform_attn_cpu.cpp',
  'taptr/model/deformable_encoder.cpp',
  'taptr/model/cost_volume.cpp',
  'taptr/model/point_decoder_layer.cpp',
  'taptr/model/point_decoder.cpp',
  'taptr/model/transformer.cpp',
  'taptr/model/window_schedule.cpp',
  'taptr/model/window_update.cpp',
  'taptr/model/taptr_model.cpp',
)

libtaptr_inc = include_directories('.')
libtaptr = library('taptr', libtaptr_sources,
  include_directories : libtaptr_inc,
  dependencies : torch_dep,
  install : true)
libtaptr_dep = declare_dependency(link_with : libtaptr, include_directories : libtaptr_inc,
  dependencies : torch_dep)
