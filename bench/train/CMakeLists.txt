add_executable(bench_train frame_store_bench.cc $<TARGET_OBJECTS:erlvlm_bench_app_main>)
target_link_libraries(bench_train PRIVATE erlvlm_train benchmark::benchmark)
target_precompile_headers(bench_train REUSE_FROM erlvlm_rl)
