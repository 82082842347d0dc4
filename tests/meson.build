check_dep = dependency('check')
test_env = environment()
test_env.set('TAPTR_TEST_DATA', meson.current_source_dir() / 'data')
test_env.set('TAPTR_TEST_SCRATCH', meson.current_build_dir() / 'scratch')
test_env.set('CK_DEFAULT_TIMEOUT', '600')
test_args = ['-DTAPTR_TEST_DATA_DEFAULT="' + meson.current_source_dir() / 'data' + '"']

test_parity = executable('test_parity', 'test_parity.cpp',
  cpp_args : test_args, dependencies : [libtaptr_dep, check_dep])
test('parity', test_parity, env : test_env, timeout : 1200, is_parallel : false)
