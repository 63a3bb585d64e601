erlvlm_add_test_suite(test_offline SOURCES collect_test.cc offline_test.cc LIBS erlvlm_offline)
