add_executable(bench_offline offline_rate_bench.cc)
target_include_directories(bench_offline PRIVATE ${CMAKE_SOURCE_DIR}/tests/teacher)
target_link_libraries(bench_offline PRIVATE erlvlm_offline benchmark::benchmark_main)
