# The hand-written CPU kernels of the image CNN, torch-free: one instruction-set choice
# (kernel_level.h), a file per instruction set's loops, each with a plain reference path
# (image_nets_reference.cc) its tests compare with.
add_library(erlvlm_reward_kernels STATIC
  kernel_level.cc conv_infer_kernel.cc conv_infer_avx512.cc conv_infer_avx2.cc image_nets_reference.cc
  conv_grad_kernel.cc conv_grad_avx512.cc conv_grad_avx2.cc)
target_link_libraries(erlvlm_reward_kernels PUBLIC erlvlm_core)

add_library(erlvlm_reward STATIC
  config.cc sampler.cc example_dataset.cc model_dir.cc  # no torch
  rating_model.cc ensemble.cc image_input.cc trainer.cc dataset.cc archive_file.cc)
# Its public headers (erlvlm/reward/...); a library sees only the headers of what it links.
target_include_directories(erlvlm_reward PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(erlvlm_reward PUBLIC erlvlm_core erlvlm_compute ${TORCH_LIBRARIES} PRIVATE erlvlm_reward_kernels)
# libtorch's headers dominate compile time: precompile them once for the module's torch files.
set_source_files_properties(config.cc sampler.cc example_dataset.cc model_dir.cc PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
target_precompile_headers(erlvlm_reward PRIVATE <torch/torch.h>)
