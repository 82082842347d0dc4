# GStreamer tests: the plugin and the meta library from this build tree only.
gst_test_env = environment()
gst_test_env.set('GST_PLUGIN_PATH_1_0', meson.project_build_root() / 'gst-taptr')
gst_test_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry.bin')
gst_test_env.set('GI_TYPELIB_PATH', meson.project_build_root() / 'gst-taptr' / 'meta')
gst_test_env.set('LD_LIBRARY_PATH', meson.project_build_root() / 'gst-taptr' / 'meta')
gst_test_env.set('TAPTR_TEST_DATA', meson.project_source_root() / 'tests' / 'data')
gst_test_env.set('TAPTR_TEST_SCRATCH', meson.current_build_dir() / 'scratch')
gst_test_env.set('CK_DEFAULT_TIMEOUT', '600')
gst_check_dep = dependency('gstreamer-check-1.0')

# --- meta and overlay tests ---
# These run stock elements (appsrc, videoscale, videoconvert, videoflip, ...):
# the system plugins are scanned too, into a registry of their own.
meta_test_env = gst_test_env
meta_test_env.set('GST_PLUGIN_SYSTEM_PATH_1_0', gst_dep.get_variable(pkgconfig : 'pluginsdir'))
meta_test_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-meta.bin')
meta_test_env.set('CK_DEFAULT_TIMEOUT', '60')
test_taptr_meta = executable('test_taptr_meta', 'test_taptr_meta.c',
  c_args : ['-Wno-unused-parameter'],
  dependencies : [gsttaptrmeta_dep, gst_check_dep])
test('taptr-meta', test_taptr_meta, env : meta_test_env, timeout : 60)
if gsttaptrmeta_gir_deps.length() > 0
  test('taptr-meta-python', find_program('/usr/bin/python3', 'python3'),
    args : [files('test-taptr-meta.py')],
    env : meta_test_env, timeout : 60, depends : gsttaptrmeta_gir_deps)
endif
overlay_test_env = meta_test_env
overlay_test_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-overlay.bin')
test_taptr_overlay = executable('test_taptr_overlay', 'test_taptr_overlay.c',
  c_args : ['-Wno-unused-parameter'],
  dependencies : [gsttaptrmeta_dep, gst_video_dep, gst_check_dep, meson.get_compiler('c').find_library('m')])
test('taptr-overlay', test_taptr_overlay, env : overlay_test_env, timeout : 120, depends : gsttaptr_plugin)

# --- the element's classes on their own ---
test_tracking_session = executable('test_tracking_session', 'test_tracking_session.cpp',
  cpp_args : test_args, dependencies : [taptr_element_core_dep, check_dep])
session_env = gst_test_env
test('tracking-session', test_tracking_session, env : session_env, timeout : 300, is_parallel : false)
test_track_output = executable('test_track_output', 'test_track_output.cpp',
  cpp_args : test_args, dependencies : [taptr_element_core_dep, check_dep])
test('track-output', test_track_output, env : gst_test_env, timeout : 60)

# --- element and pipeline tests ---
# They run stock elements too (videotestsrc, fakesink): system plugins in a
# registry of their own.
element_test_env = gst_test_env
element_test_env.set('GST_PLUGIN_SYSTEM_PATH_1_0', gst_dep.get_variable(pkgconfig : 'pluginsdir'))
element_test_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-element.bin')
test_taptr_element = executable('test_taptr_element', 'test_taptr_element.c',
  c_args : ['-Wno-unused-parameter'],
  dependencies : [gsttaptrmeta_dep, gst_video_dep, gst_check_dep, meson.get_compiler('c').find_library('m')])
test('taptr-element', test_taptr_element, env : element_test_env, timeout : 600, is_parallel : false,
  depends : gsttaptr_plugin)
element_library_env = element_test_env
element_library_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-element-library.bin')
element_library_env.set('TAPTR_DEFAULT_MODEL', meson.project_source_root() / 'models' / 'taptr-default.safetensors')
test_element_equals_library = executable('test_element_equals_library', 'test_element_equals_library.cpp',
  dependencies : [gsttaptrmeta_dep, gst_video_dep, gst_check_dep, taptr_element_core_dep, libtaptr_train_dep])
test('element-equals-library', test_element_equals_library, env : element_library_env, timeout : 600,
  is_parallel : false, depends : gsttaptr_plugin)
pipelines_env = element_test_env
pipelines_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-pipelines.bin')
test('pipelines', find_program('test-pipelines.sh'), env : pipelines_env, timeout : 600, is_parallel : false,
  depends : gsttaptr_plugin)
test('examples', find_program('test-examples.sh'), args : [print_points], env : pipelines_env,
  timeout : 300, is_parallel : false,
  depends : [gsttaptr_plugin, print_points] + gsttaptrmeta_gir_deps)
# RTSP: a real server on 127.0.0.1 (gst-rtsp-server through Python, the GstRtspServer typelib);
# skipped (77) without it.
rtsp_env = pipelines_env
rtsp_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-rtsp.bin')
foreach rtsp_case : ['track', 'serve']
  test('rtsp-' + rtsp_case, find_program('/usr/bin/python3', 'python3'), args : [files('test-rtsp.py'), rtsp_case],
    env : rtsp_env, timeout : 180, is_parallel : false, depends : gsttaptr_plugin)
endforeach

# A long run with edits, printing resident memory (docs/hardening.md); not a test.
taptr_soak = executable('taptr-soak', 'taptr-soak.c',
  c_args : ['-Wno-unused-parameter'], dependencies : [gsttaptrmeta_dep, gst_dep])

# The element under a video editor: a GES timeline of two clips with
# in-points (ges-launch-1.0, ges1.0-tools), the default model; SKIP without
# ges-launch-1.0 or opencv-doc's vtest.avi.
ges_env = element_test_env
ges_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-ges.bin')
test('ges-timeline', find_program('/usr/bin/python3', 'python3'),
  args : [files('test-ges.py'), meson.current_build_dir() / 'scratch' / 'ges',
          meson.project_source_root() / 'models' / default_model_name],
  env : ges_env, timeout : 300, is_parallel : false, depends : gsttaptr_plugin)

# The plugin and taptr-track link the tracker library alone: no training,
# synthetic-data or evaluation code in what they load.
test('plugin-dependencies', find_program('/usr/bin/python3', 'python3'),
  args : [files('test-plugin-dependencies.py'), meson.project_source_root(), libtaptr_train.full_path(),
          gsttaptr_plugin.full_path(), taptr_track.full_path()],
  timeout : 60, depends : [gsttaptr_plugin, taptr_track, libtaptr_train])
