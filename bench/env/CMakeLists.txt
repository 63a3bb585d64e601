add_executable(bench_env env_bench.cc)
target_link_libraries(bench_env PRIVATE erlvlm_env benchmark::benchmark_main)
