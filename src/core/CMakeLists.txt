find_package(PkgConfig REQUIRED)
pkg_check_modules(STB REQUIRED IMPORTED_TARGET stb)

add_library(erlvlm_core STATIC config.cc gnuplot.cc image.cc progress.cc system.cc)
target_include_directories(erlvlm_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(erlvlm_core PUBLIC yaml-cpp fmt::fmt nlohmann_json::nlohmann_json
                                  Threads::Threads OpenMP::OpenMP_CXX PRIVATE PkgConfig::STB)
