add_executable(bench_reward bench_reward.cc)
target_link_libraries(bench_reward PRIVATE erlvlm_reward benchmark::benchmark)
target_precompile_headers(bench_reward PRIVATE <torch/torch.h>)
target_include_directories(bench_reward PRIVATE ${CMAKE_SOURCE_DIR}/src/reward)  # its kernels
