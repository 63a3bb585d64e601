erlvlm_add_test_suite(test_teacher
  SOURCES offline_test.cc gemini_test.cc openai_test.cc cli_config_test.cc hostile_test.cc
  LIBS erlvlm_teacher)
