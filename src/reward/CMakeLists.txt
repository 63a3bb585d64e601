add_library(erlvlm_reward STATIC
  config.cc sampler.cc example_dataset.cc        # no torch
  rating_model.cc ensemble.cc image_input.cc trainer.cc dataset.cc archive_file.cc
  # the hand-written kernels, no torch: one instruction-set choice (kernel_level.h), a file per
  # instruction set's loops
  kernel_level.cc conv_infer_kernel.cc conv_infer_avx512.cc conv_infer_avx2.cc image_nets_reference.cc
  conv_grad_kernel.cc conv_grad_avx512.cc conv_grad_avx2.cc)
target_link_libraries(erlvlm_reward PUBLIC erlvlm_core erlvlm_compute ${TORCH_LIBRARIES})
# libtorch's headers dominate compile time: precompile them once for the module's torch files.
set_source_files_properties(config.cc sampler.cc example_dataset.cc kernel_level.cc conv_infer_kernel.cc
  conv_infer_avx512.cc conv_infer_avx2.cc image_nets_reference.cc conv_grad_kernel.cc conv_grad_avx512.cc
  conv_grad_avx2.cc PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
target_precompile_headers(erlvlm_reward PRIVATE <torch/torch.h>)
