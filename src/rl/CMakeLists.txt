add_library(erlvlm_rl STATIC replay_buffer.cc sac.cc state_entropy.cc)
target_link_libraries(erlvlm_rl PUBLIC erlvlm_core ${TORCH_LIBRARIES})
target_precompile_headers(erlvlm_rl PRIVATE <torch/torch.h>)
