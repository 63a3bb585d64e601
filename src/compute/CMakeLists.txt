# Process-wide compute settings (threads, libtorch's CPU block cache): on c10 / ATen, so that
# core stays torch-free and rl need not link reward for them.
add_library(erlvlm_compute STATIC threads.cc cpu_memory.cc)
target_link_libraries(erlvlm_compute PUBLIC erlvlm_core ${TORCH_LIBRARIES} PRIVATE ${CMAKE_DL_LIBS})
