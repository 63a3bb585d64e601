add_executable(bench_teacher teacher_bench.cc)
target_include_directories(bench_teacher PRIVATE ${CMAKE_SOURCE_DIR}/tests/teacher)
target_link_libraries(bench_teacher PRIVATE erlvlm_teacher benchmark::benchmark_main)
