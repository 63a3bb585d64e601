add_library(erlvlm_rl STATIC dense.cc replay_buffer.cc sac.cc sac_gradients.cc sac_autograd.cc iql.cc state_entropy.cc vector_kernels.cc)
# Its public headers (erlvlm/rl/...); a library sees only the headers of what it links.
target_include_directories(erlvlm_rl PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# oneDNN (libdnnl-dev): the same library libtorch loads, called directly for the policies' sgemm.
find_path(DNNL_INCLUDE_DIR dnnl.h REQUIRED)
find_library(DNNL_LIBRARY dnnl REQUIRED)
target_include_directories(erlvlm_rl PRIVATE ${DNNL_INCLUDE_DIR})
target_link_libraries(erlvlm_rl PUBLIC erlvlm_core ${TORCH_LIBRARIES} PRIVATE ${DNNL_LIBRARY})
target_precompile_headers(erlvlm_rl PRIVATE <torch/torch.h>)
# The elementwise loops: no torch headers, and sqrt without errno so that Adam's loop vectorises.
set_source_files_properties(vector_kernels.cc PROPERTIES SKIP_PRECOMPILE_HEADERS ON COMPILE_OPTIONS -fno-math-errno)
