find_package(OpenSSL REQUIRED)

add_library(erlvlm_teacher STATIC
  client.cc consistency.cc prompts.cc schema.cc store.cc synthetic.cc tiling.cc
  vlm_teacher.cc wire_gemini.cc wire_openai.cc)
target_link_libraries(erlvlm_teacher PUBLIC erlvlm_core OpenSSL::SSL OpenSSL::Crypto Threads::Threads)
# Every translation unit that includes <httplib.h> (the teacher, its tests and benchmarks) must
# see the same definition.
target_compile_definitions(erlvlm_teacher PUBLIC CPPHTTPLIB_OPENSSL_SUPPORT)
