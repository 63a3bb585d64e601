erlvlm_add_test_suite(test_reward
  SOURCES rating_model_test.cc sampler_test.cc ensemble_test.cc dataset_test.cc
          trainer_test.cc cli_test.cc conv_infer_kernel_test.cc
          conv_grad_kernel_test.cc dataset_fuzz_test.cc
  LIBS erlvlm_reward erlvlm_reward_kernels)
target_precompile_headers(test_reward PRIVATE <torch/torch.h>)
target_include_directories(test_reward PRIVATE ${CMAKE_SOURCE_DIR}/src/reward)  # its kernels
# The CLI tests run the real program.
add_dependencies(test_reward erlvlm)
