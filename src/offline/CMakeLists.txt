# Offline RL from demonstrations: collect them in the simulator, rate their frames, relabel their
# rewards with a learned model, and train IQL or BC on them.
add_library(erlvlm_offline STATIC collect.cc rate.cc relabel.cc offline_train.cc)
# Its public headers (erlvlm/offline/...); a library sees only the headers of what it links.
target_include_directories(erlvlm_offline PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# The torch files reuse the rl module's precompiled torch header.
set_source_files_properties(collect.cc PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
erlvlm_reuse_torch_pch(erlvlm_offline)
target_link_libraries(erlvlm_offline PUBLIC erlvlm_train erlvlm_data erlvlm_reward erlvlm_rl erlvlm_teacher erlvlm_env erlvlm_core erlvlm_compute)
