add_executable(erlvlm erlvlm.cc)
target_link_libraries(erlvlm PRIVATE erlvlm_core CLI11::CLI11)
# One file of sub-commands per module:
target_sources(erlvlm PRIVATE cmd_reward.cc)
target_link_libraries(erlvlm PRIVATE erlvlm_reward)
target_sources(erlvlm PRIVATE cmd_env.cc)
target_link_libraries(erlvlm PRIVATE erlvlm_env)
target_sources(erlvlm PRIVATE cmd_teacher.cc)
target_link_libraries(erlvlm PRIVATE erlvlm_teacher)
