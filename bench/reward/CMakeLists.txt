add_executable(bench_reward bench_reward.cc)
target_link_libraries(bench_reward PRIVATE erlvlm_reward erlvlm_reward_kernels benchmark::benchmark)
target_precompile_headers(bench_reward PRIVATE <torch/torch.h>)
target_include_directories(bench_reward PRIVATE ${CMAKE_SOURCE_DIR}/src/reward)  # its kernels
# Not a Google Benchmark: bf16 inference's error on a fitted model along expert episodes
# (docs/REWARD.md, "bf16 inference").
add_executable(bench_reward_bf16_error bf16_error.cc)
target_link_libraries(bench_reward_bf16_error PRIVATE erlvlm_reward erlvlm_env)
target_precompile_headers(bench_reward_bf16_error REUSE_FROM bench_reward)
