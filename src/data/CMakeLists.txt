# Demonstration datasets (robomimic's HDF5 layout) through Debian's serial HDF5 C library.
# pkg-config, like the other system libraries: FindHDF5's C probe needs the C language, which this
# C++-only project does not enable.
find_package(PkgConfig REQUIRED)
pkg_check_modules(HDF5 REQUIRED IMPORTED_TARGET hdf5)
add_library(erlvlm_data STATIC hdf5_io.cc)
# Its public headers (erlvlm/data/...); a library sees only the headers of what it links.
target_include_directories(erlvlm_data PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(erlvlm_data PUBLIC erlvlm_core PRIVATE PkgConfig::HDF5)
