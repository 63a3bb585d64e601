erlvlm_add_test_suite(test_data SOURCES hdf5_io_test.cc LIBS erlvlm_data)
