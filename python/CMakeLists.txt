# The Python module: erlvlm/_erlvlm*.so (pybind11) next to the package's .py files in
# ${CMAKE_BINARY_DIR}/python/erlvlm, so that folder is importable as it stands (scripts/setup.sh
# puts it on Debian's python3 path with a .pth file; docs/PYTHON.md).
#
# Built for Debian's /usr/bin/python3 unless -DPython_EXECUTABLE says otherwise: its
# python3-numpy and python3-pytest are the ones the module and its tests use (a python3 earlier
# on PATH, e.g. pyenv's, may lack them).
if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python_EXECUTABLE /usr/bin/python3)
endif()
find_package(Python 3.8 COMPONENTS Interpreter Development.Module)
set(PYBIND11_FINDPYTHON ON)
if(Python_FOUND)
  find_package(pybind11 CONFIG)
endif()
if(NOT Python_FOUND OR NOT pybind11_FOUND)
  # The C++ build goes on without it; scripts/setup.sh installs what is missing.
  message(WARNING "not building the Python module (import erlvlm): python3-dev or pybind11-dev is missing "
                  "(bash scripts/setup.sh installs them; -DERLVLM_BUILD_PYTHON=OFF silences this)")
  return()
endif()

# The static libraries the extension links are position-independent (the top-level
# CMAKE_POSITION_INDEPENDENT_CODE).
set(ERLVLM_PYTHON_DIR ${CMAKE_BINARY_DIR}/python)
# NO_EXTRAS: no link-time optimisation (a minute more per link, for a binding layer).
# reward_binding.cc is the only file that includes libtorch's headers.
pybind11_add_module(_erlvlm MODULE NO_EXTRAS
  src/module.cc src/env_binding.cc src/vec_env.cc src/reward_binding.cc src/teacher_binding.cc
  src/train_binding.cc)
target_link_libraries(_erlvlm PRIVATE erlvlm_offline erlvlm_train erlvlm_reward erlvlm_env erlvlm_teacher erlvlm_core)
set_target_properties(_erlvlm PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${ERLVLM_PYTHON_DIR}/erlvlm)

# The package's Python files, copied at configure time (an edit re-runs the configure step).
file(GLOB ERLVLM_PY_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/erlvlm/*.py)
foreach(py ${ERLVLM_PY_FILES})
  get_filename_component(name ${py} NAME)
  configure_file(${py} ${ERLVLM_PYTHON_DIR}/erlvlm/${name} COPYONLY)
endforeach()

if(ERLVLM_BUILD_TESTS)
  add_subdirectory(${CMAKE_SOURCE_DIR}/tests/python ${CMAKE_BINARY_DIR}/tests/python)
endif()
