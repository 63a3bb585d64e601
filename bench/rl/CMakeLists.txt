add_executable(bench_rl bench_rl.cc $<TARGET_OBJECTS:erlvlm_bench_app_main>)
target_link_libraries(bench_rl PRIVATE erlvlm_rl erlvlm_compute benchmark::benchmark)
erlvlm_reuse_torch_pch(bench_rl)
