add_executable(bench_train frame_store_bench.cc $<TARGET_OBJECTS:erlvlm_bench_app_main>)
target_link_libraries(bench_train PRIVATE erlvlm_train benchmark::benchmark)
erlvlm_reuse_torch_pch(bench_train)

add_executable(bench_async_feedback async_feedback_bench.cc $<TARGET_OBJECTS:erlvlm_bench_app_main>)
target_include_directories(bench_async_feedback PRIVATE ${CMAKE_SOURCE_DIR}/tests/teacher)
target_compile_definitions(bench_async_feedback PRIVATE ERLVLM_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
target_link_libraries(bench_async_feedback PRIVATE erlvlm_train benchmark::benchmark)
