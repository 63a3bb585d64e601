add_library(erlvlm_reward STATIC placeholder.cc)
target_link_libraries(erlvlm_reward PUBLIC erlvlm_core)
