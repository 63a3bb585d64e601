# One GoogleTest program per module; each registers its tests with CTest.
# ERLVLM_SHARED_DIR points the tests at ../shared (MetaWorld assets) when it exists.
get_filename_component(ERLVLM_SHARED_DIR ${CMAKE_SOURCE_DIR}/../shared ABSOLUTE)

# LOCK names a resource the suite's tests hold one at a time (CTest's RESOURCE_LOCK).
function(erlvlm_add_test_suite name)
  cmake_parse_arguments(ARG "" "LOCK" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES} ${CMAKE_SOURCE_DIR}/tests/test_main.cc)
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gtest GTest::gmock)
  target_compile_definitions(${name} PRIVATE
    ERLVLM_SHARED_DIR="${ERLVLM_SHARED_DIR}"
    ERLVLM_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
    ERLVLM_BINARY_DIR="${CMAKE_BINARY_DIR}")
  set(lock)
  if(ARG_LOCK)
    set(lock RESOURCE_LOCK ${ARG_LOCK})
  endif()
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900 ${lock})
endfunction()

foreach(module core compute env teacher data reward similarity rl train offline sweep)
  add_subdirectory(${module})
endforeach()

# The dependency rule between modules (src/<module>, its public headers in src/<module>/include/erlvlm/<module>) as a test.
add_test(NAME ModuleLayering
         COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_SOURCE_DIR} -P ${CMAKE_SOURCE_DIR}/tests/layering/check_layering.cmake)
