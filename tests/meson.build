check_dep = dependency('check')
test_env = environment()
test_env.set('TAPTR_TEST_DATA', meson.current_source_dir() / 'data')
test_env.set('TAPTR_TEST_SCRATCH', meson.current_build_dir() / 'scratch')
test_env.set('CK_DEFAULT_TIMEOUT', '600')
test_args = ['-DTAPTR_TEST_DATA_DEFAULT="' + meson.current_source_dir() / 'data' + '"']

test_parity = executable('test_parity', 'test_parity.cpp',
  cpp_args : test_args, dependencies : [libtaptr_dep, check_dep])
test('parity', test_parity, env : test_env, timeout : 1200, is_parallel : false)

test_cli = executable('test_cli', 'test_cli.cpp',
  cpp_args : test_args, dependencies : [libtaptr_dep, check_dep])
cli_env = test_env
cli_env.set('TAPTR_TRACK', taptr_track.full_path())
test('taptr-track', test_cli, env : cli_env, timeout : 1200, is_parallel : false, depends : taptr_track)

# Debian's interpreter: it has python3-torch (a python3 earlier on PATH may not).
python3 = find_program('/usr/bin/python3', 'python3')
test('convert-official-checkpoint', python3,
  args : [files('test-convert-official-checkpoint.py'), meson.project_source_root(), meson.current_build_dir() / 'scratch' / 'convert',
          taptr_track.full_path()],
  timeout : 600, is_parallel : false, depends : taptr_track)

test_model_file = executable('test_model_file', 'test_model_file.cpp',
  cpp_args : test_args, dependencies : [libtaptr_dep, check_dep])
model_file_env = test_env
model_file_env.set('CK_EXCLUDE_TAGS', 'locale')
test('model-file', test_model_file, env : model_file_env, timeout : 300)
model_file_locale_env = test_env
model_file_locale_env.set('CK_INCLUDE_TAGS', 'locale')
test('model-file-locale', test_model_file, env : model_file_locale_env, timeout : 60)

test_model_blocks = executable('test_model_blocks', 'test_model_blocks.cpp',
  cpp_args : test_args, dependencies : [libtaptr_dep, check_dep])
test('model-blocks', test_model_blocks, env : test_env, timeout : 600, is_parallel : false)

test_online_tracker = executable('test_online_tracker', 'test_online_tracker.cpp',
  cpp_args : test_args, dependencies : [libtaptr_dep, check_dep])
test('online-tracker', test_online_tracker, env : test_env, timeout : 900, is_parallel : false)

test_tapvid_metrics = executable('test_tapvid_metrics', 'test_tapvid_metrics.cpp',
  cpp_args : test_args, dependencies : [libtaptr_train_dep, check_dep])
test('tapvid-metrics', test_tapvid_metrics, env : test_env, timeout : 120)

test_track_error_profile = executable('test_track_error_profile', 'test_track_error_profile.cpp',
  cpp_args : test_args, dependencies : [libtaptr_train_dep, check_dep])
test('track-error-profile', test_track_error_profile, env : test_env, timeout : 120)

test_subpixel_refinement = executable('test_subpixel_refinement', 'test_subpixel_refinement.cpp',
  cpp_args : test_args, dependencies : [libtaptr_dep, check_dep])
test('subpixel-refinement', test_subpixel_refinement, env : test_env, timeout : 120)

test_late_query_motion = executable('test_late_query_motion', 'test_late_query_motion.cpp',
  cpp_args : test_args, dependencies : [libtaptr_dep, check_dep])
test('late-query-motion', test_late_query_motion, env : test_env, timeout : 120)

test_reacquisition = executable('test_reacquisition', 'test_reacquisition.cpp',
  cpp_args : test_args, dependencies : [libtaptr_dep, check_dep])
test('reacquisition', test_reacquisition, env : test_env, timeout : 60)

test_correction_feedback = executable('test_correction_feedback', 'test_correction_feedback.cpp',
  cpp_args : test_args, dependencies : [libtaptr_train_dep, check_dep])
test('correction-feedback', test_correction_feedback, env : test_env, timeout : 300, is_parallel : false)

test_visibility_check = executable('test_visibility_check', 'test_visibility_check.cpp',
  cpp_args : test_args, dependencies : [libtaptr_dep, check_dep])
test('visibility-check', test_visibility_check, env : test_env, timeout : 60)

test_taptr_eval = executable('test_taptr_eval', 'test_taptr_eval.cpp',
  cpp_args : test_args, dependencies : [libtaptr_dep, check_dep])
eval_env = test_env
eval_env.set('TAPTR_EVAL', taptr_eval.full_path())
test('taptr-eval', test_taptr_eval, env : eval_env, timeout : 300, depends : taptr_eval)

test_training = executable('test_training', 'test_training.cpp',
  cpp_args : test_args, dependencies : [libtaptr_train_dep, check_dep])
training_env = test_env
training_env.set('TAPTR_TRAIN', taptr_train.full_path())
test('training', test_training, env : training_env, timeout : 600, is_parallel : false, depends : taptr_train)

test_training_kernels = executable('test_training_kernels', 'test_training_kernels.cpp',
  cpp_args : test_args, dependencies : [libtaptr_train_dep, check_dep])
test('training-kernels', test_training_kernels, env : test_env, timeout : 300, is_parallel : false)

test_training_augmentation = executable('test_training_augmentation', 'test_training_augmentation.cpp',
  cpp_args : test_args, dependencies : [libtaptr_train_dep, check_dep])
test('training-augmentation', test_training_augmentation, env : test_env, timeout : 120)

if opencv_found
  test_taptr_baseline = executable('test_taptr_baseline', 'test_taptr_baseline.cpp',
    cpp_args : test_args, dependencies : [libtaptr_dep, check_dep])
  baseline_env = test_env
  baseline_env.set('TAPTR_BASELINE', taptr_baseline.full_path())
  baseline_env.set('TAPTR_EVAL', taptr_eval.full_path())
  test('taptr-baseline', test_taptr_baseline, env : baseline_env, timeout : 120, depends : [taptr_baseline, taptr_eval])

  test('evaluation-report', python3,
    args : [files('test-evaluation-report.py'), meson.project_source_root(), meson.project_build_root(),
            meson.current_build_dir() / 'scratch' / 'evaluation-report'],
    timeout : 900, is_parallel : false,
    depends : [taptr_synth, taptr_track, taptr_baseline, taptr_eval, taptr_bench])
endif

test('still-point-spread', python3,
  args : [files('test-still-point-spread.py'), meson.project_source_root(), meson.current_build_dir() / 'scratch' / 'still-point-spread'],
  timeout : 60)

test('device-session', find_program('bash'),
  args : [files('test-device-session.sh'), meson.project_source_root(), meson.project_build_root(),
          meson.current_build_dir() / 'scratch' / 'device-session'],
  timeout : 900, is_parallel : false, depends : [taptr_train, taptr_bench, test_parity])

test('training-campaign', python3,
  args : [files('test-training-campaign.py'), meson.project_source_root(), meson.current_build_dir() / 'scratch' / 'training-campaign'],
  timeout : 60)

test('vtest-truth', python3,
  args : [files('test-vtest-truth.py'), meson.project_source_root(), meson.current_build_dir() / 'scratch' / 'vtest-truth'],
  timeout : 120)

test('tapvid-to-clips', python3,
  args : [files('test-tapvid-to-clips.py'), meson.project_source_root(), meson.current_build_dir() / 'scratch' / 'tapvid-to-clips',
          taptr_eval.full_path()],
  timeout : 120, depends : taptr_eval)

test('independent-set', python3,
  args : [files('test-independent-set.py'), meson.project_source_root(), meson.project_build_root(),
          meson.current_build_dir() / 'scratch' / 'independent-set'],
  timeout : 120, depends : [taptr_eval, taptr_track])

test('photo-disjointness', python3,
  args : [files('test-photo-disjointness.py'), meson.project_source_root()],
  timeout : 300)

test_synthetic_video = executable('test_synthetic_video', 'test_synthetic_video.cpp',
  cpp_args : test_args, dependencies : [libtaptr_train_dep, check_dep])
synth_env = test_env
synth_env.set('TAPTR_SYNTH', taptr_synth.full_path())
synth_env.set('MAKE_TEXTURE_BANK', meson.project_source_root() / 'tools' / 'make-texture-bank')
test('synthetic-video', test_synthetic_video, env : synth_env, timeout : 300, depends : taptr_synth)
test_synthetic_real_effects = executable('test_synthetic_real_effects', 'test_synthetic_real_effects.cpp',
  cpp_args : test_args, dependencies : [libtaptr_train_dep, check_dep])
real_effects_env = test_env
real_effects_env.set('CK_EXCLUDE_TAGS', 'golden')
test('synthetic-real-effects', test_synthetic_real_effects, env : real_effects_env, timeout : 300)
real_effects_golden_env = test_env
real_effects_golden_env.set('CK_INCLUDE_TAGS', 'golden')
test('synthetic-real-effects-golden', test_synthetic_real_effects, env : real_effects_golden_env, timeout : 120)

test_data_parallel = executable('test_data_parallel', 'test_data_parallel.cpp',
  cpp_args : test_args, dependencies : [libtaptr_train_dep, check_dep])
test('data-parallel', test_data_parallel, env : training_env, timeout : 900, is_parallel : false, depends : taptr_train)

test_late_queries = executable('test_late_queries', 'test_late_queries.cpp',
  cpp_args : test_args, dependencies : [libtaptr_train_dep, check_dep])
test('late-queries', test_late_queries, env : test_env, timeout : 600, is_parallel : false)

test('average-models', python3,
  args : [files('test-average-models.py'), meson.project_source_root(), meson.current_build_dir() / 'scratch' / 'average-models'],
  timeout : 60)
