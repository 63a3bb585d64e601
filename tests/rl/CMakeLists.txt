erlvlm_add_test_suite(test_rl SOURCES dense_test.cc replay_buffer_test.cc state_entropy_test.cc sac_test.cc sac_gradients_test.cc LIBS erlvlm_rl)
target_precompile_headers(test_rl REUSE_FROM erlvlm_rl)
