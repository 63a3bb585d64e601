erlvlm_add_test_suite(test_env SOURCES env_test.cc render_test.cc rollout_test.cc LIBS erlvlm_env)
# The tests also check internals (the simulator behind an Env, the reward utilities).
target_include_directories(test_env PRIVATE ${CMAKE_SOURCE_DIR}/src/env)
