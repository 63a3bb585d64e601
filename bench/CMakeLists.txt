# Google Benchmark programs: speed figures live here, not in timed tests.
foreach(module core env teacher reward rl train)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
