# Process-wide compute settings (threads, libtorch's CPU block cache): on c10 / ATen, so that
# core stays torch-free and rl need not link reward for them.
add_library(erlvlm_compute STATIC threads.cc cpu_memory.cc)
# Its public headers (erlvlm/compute/...); a library sees only the headers of what it links.
target_include_directories(erlvlm_compute PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(erlvlm_compute PUBLIC erlvlm_core ${TORCH_LIBRARIES} PRIVATE ${CMAKE_DL_LIBS})
