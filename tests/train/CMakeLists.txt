erlvlm_add_test_suite(test_train SOURCES train_test.cc loop_parts_test.cc frame_store_test.cc run_dir_test.cc LIBS erlvlm_train erlvlm_similarity)  # similarity: step_rewards.h
target_include_directories(test_train PRIVATE ${CMAKE_SOURCE_DIR}/src/train)  # the loop's parts
set_source_files_properties(frame_store_test.cc run_dir_test.cc PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
erlvlm_reuse_torch_pch(test_train)
