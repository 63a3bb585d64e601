erlvlm_add_test_suite(test_teacher
  SOURCES offline_test.cc gemini_test.cc openai_test.cc cli_config_test.cc hostile_test.cc synthetic_test.cc
  LIBS erlvlm_teacher erlvlm_env)  # env: the scripted experts the presets are calibrated on
