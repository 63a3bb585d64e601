erlvlm_add_test_suite(test_env SOURCES env_test.cc render_test.cc LIBS erlvlm_env)
