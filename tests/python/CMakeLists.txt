# The Python API's pytest suites (Debian's python3-pytest), one CTest test per file so that
# `ctest -j 2` runs them side by side. They import the built package from
# ${CMAKE_BINARY_DIR}/python and call the built CLI where they compare with it.
set(ERLVLM_PYTEST_ENV
  "PYTHONPATH=${CMAKE_BINARY_DIR}/python:${CMAKE_CURRENT_BINARY_DIR}"
  "PYTHONDONTWRITEBYTECODE=1"
  "ERLVLM_CLI=$<TARGET_FILE:erlvlm>"
  "ERLVLM_SOURCE_DIR=${CMAKE_SOURCE_DIR}")
foreach(suite env vector reward train teacher offline)
  add_test(NAME python_${suite}
           COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider
                   ${CMAKE_CURRENT_SOURCE_DIR}/test_${suite}.py
           WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
  set_tests_properties(python_${suite} PROPERTIES ENVIRONMENT "${ERLVLM_PYTEST_ENV}" TIMEOUT 300)
endforeach()

# The C++ teacher tests' stand-in VLM server, importable by test_teacher.py.
find_package(PkgConfig REQUIRED)
pkg_check_modules(FAKE_VLM_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
pybind11_add_module(_fake_vlm MODULE NO_EXTRAS fake_vlm_module.cc)
target_link_libraries(_fake_vlm PRIVATE PkgConfig::FAKE_VLM_HTTPLIB nlohmann_json::nlohmann_json)
set_target_properties(_fake_vlm PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
