erlvlm_add_test_suite(test_rl SOURCES dense_test.cc replay_buffer_test.cc state_entropy_test.cc sac_test.cc sac_gradients_test.cc iql_test.cc subnormal_test.cc LIBS erlvlm_rl erlvlm_compute)
target_include_directories(test_rl PRIVATE ${CMAKE_SOURCE_DIR}/src/rl)  # its kernels
erlvlm_reuse_torch_pch(test_rl)
