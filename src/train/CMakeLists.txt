find_package(PkgConfig REQUIRED)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)

add_library(erlvlm_train STATIC
  schema.cc report.cc frame_store.cc run_dir.cc settings.cc checkpoint_state.cc metrics_table.cc  # no torch
  step_store.cc step_rewards.cc feedback.cc evaluation.cc loop.cc)
# Its public headers (erlvlm/train/...); a library sees only the headers of what it links.
target_include_directories(erlvlm_train PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(erlvlm_train PUBLIC erlvlm_rl erlvlm_reward erlvlm_env erlvlm_teacher erlvlm_core
                                   PRIVATE erlvlm_similarity PkgConfig::ZSTD)
# The libtorch files reuse the rl module's precompiled torch header.
set_source_files_properties(schema.cc report.cc frame_store.cc run_dir.cc settings.cc checkpoint_state.cc metrics_table.cc
                            PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
erlvlm_reuse_torch_pch(erlvlm_train)
