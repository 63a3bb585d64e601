erlvlm_add_test_suite(test_core SOURCES aligned_vector_test.cc config_test.cc image_test.cc progress_test.cc
                                  system_test.cc LIBS erlvlm_core)
