erlvlm_add_test_suite(test_reward
  SOURCES rating_model_test.cc sampler_test.cc ensemble_test.cc dataset_test.cc
          trainer_test.cc cli_test.cc cpu_memory_test.cc
  LIBS erlvlm_reward)
target_precompile_headers(test_reward PRIVATE <torch/torch.h>)
# The CLI tests run the real program.
add_dependencies(test_reward erlvlm)
