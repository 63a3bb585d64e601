# erlvlm sweep: grids of training runs, run here or as a Slurm array. No libtorch header: it
# only reads run directories and resolves configs with the train command's schema.
add_library(erlvlm_sweep STATIC grid.cc run_state.cc local.cc slurm.cc)
target_include_directories(erlvlm_sweep PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(erlvlm_sweep PUBLIC erlvlm_train erlvlm_core)
