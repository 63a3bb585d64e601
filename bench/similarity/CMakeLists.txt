add_executable(bench_similarity bench_similarity.cc)
target_link_libraries(bench_similarity PRIVATE erlvlm_similarity erlvlm_compute benchmark::benchmark)
target_compile_definitions(bench_similarity PRIVATE ERLVLM_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
