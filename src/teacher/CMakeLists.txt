find_package(OpenSSL REQUIRED)
find_package(PkgConfig REQUIRED)
# Debian's libcpp-httplib-dev ships httplib compiled (libcpp-httplib.so, split mode); its .pc
# file carries the defines (OpenSSL, zlib, brotli) every includer must see.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

add_library(erlvlm_teacher STATIC
  client.cc consistency.cc prompts.cc schema.cc store.cc synthetic.cc tiling.cc
  vlm_teacher.cc wire_gemini.cc wire_openai.cc)
# Its public headers (erlvlm/teacher/...); a library sees only the headers of what it links.
target_include_directories(erlvlm_teacher PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(erlvlm_teacher PUBLIC erlvlm_core PkgConfig::HTTPLIB OpenSSL::SSL
                                     OpenSSL::Crypto Threads::Threads)
