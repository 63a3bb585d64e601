find_package(OpenSSL REQUIRED)
find_package(PkgConfig REQUIRED)
# Debian's libcpp-httplib-dev ships httplib compiled (libcpp-httplib.so, split mode); its .pc
# file carries the defines (OpenSSL, zlib, brotli) every includer must see.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

add_library(erlvlm_teacher STATIC
  client.cc consistency.cc prompts.cc schema.cc store.cc synthetic.cc tiling.cc
  vlm_teacher.cc wire_gemini.cc wire_openai.cc)
target_link_libraries(erlvlm_teacher PUBLIC erlvlm_core PkgConfig::HTTPLIB OpenSSL::SSL
                                     OpenSSL::Crypto Threads::Threads)
