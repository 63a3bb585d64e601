cmake_minimum_required(VERSION 3.18)
project(erlvlm VERSION 0.2.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(ERLVLM_BUILD_TESTS "Build the GoogleTest suites" ON)
option(ERLVLM_BUILD_BENCH "Build the Google Benchmark programs" ON)

# Every library also goes into the Python extension (a shared object).
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

find_package(Threads REQUIRED)
# libtorch runs on OpenMP (libgomp); at::parallel_for in our own code is parallel only when it
# is compiled with OpenMP too: without it the header falls back to a serial loop.
find_package(OpenMP REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(fmt REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
# Torch's CMake config adds -D_GLIBCXX_USE_CXX11_ABI and its include dirs.
find_package(Torch REQUIRED)

# Targets that reuse erlvlm_rl's precompiled torch headers. An executable must compile as that
# library does (-fPIC, not CMake's -fPIE), or GCC drops the PCH with -Winvalid-pch and parses
# torch's headers once more per unit; -fPIC objects still link into a PIE.
function(erlvlm_reuse_torch_pch target)
  target_precompile_headers(${target} REUSE_FROM erlvlm_rl)
  get_target_property(type ${target} TYPE)
  if(type STREQUAL "EXECUTABLE")
    set_target_properties(${target} PROPERTIES POSITION_INDEPENDENT_CODE OFF)
    target_compile_options(${target} PRIVATE -fPIC)
  endif()
endfunction()

# Modules, in dependency order (each may use only the ones before it). Each module's public
# headers are in src/<module>/include/erlvlm/<module>/ and reach only the targets that link it,
# so an include of a module not linked fails to compile:
# core <- compute, env, teacher, data <- reward, similarity, rl <- train <- offline, sweep <- apps.
foreach(module core compute env teacher data reward similarity rl train offline sweep)
  add_subdirectory(src/${module})
endforeach()

add_subdirectory(apps)

if(ERLVLM_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  add_subdirectory(tests)
endif()

if(ERLVLM_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()

# `import erlvlm` (pybind11, for /usr/bin/python3): python/ and its pytest suite, tests/python.
option(ERLVLM_BUILD_PYTHON "Build the Python module erlvlm (pybind11-dev, python3-dev)" ON)
if(ERLVLM_BUILD_PYTHON)
  add_subdirectory(python)
endif()
