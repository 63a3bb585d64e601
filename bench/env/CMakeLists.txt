get_filename_component(ERLVLM_SHARED_DIR ${CMAKE_SOURCE_DIR}/../shared ABSOLUTE)
add_executable(bench_env env_bench.cc)
target_link_libraries(bench_env PRIVATE erlvlm_env benchmark::benchmark_main)
# The physics baseline reaches into the simulator behind an Env.
target_include_directories(bench_env PRIVATE ${CMAKE_SOURCE_DIR}/src/env)
target_compile_definitions(bench_env PRIVATE ERLVLM_SHARED_DIR="${ERLVLM_SHARED_DIR}")
