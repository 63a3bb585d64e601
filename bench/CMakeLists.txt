# Google Benchmark programs: speed figures live here, not in timed tests.
# The main() of those that time the app's own paths (its start-up's memory settings).
add_library(erlvlm_bench_app_main OBJECT common/app_start_main.cc)
target_link_libraries(erlvlm_bench_app_main PRIVATE erlvlm_reward benchmark::benchmark)
set_source_files_properties(common/app_start_main.cc PROPERTIES SKIP_PRECOMPILE_HEADERS ON)

foreach(module env teacher reward similarity rl train offline)
  add_subdirectory(${module})
endforeach()
