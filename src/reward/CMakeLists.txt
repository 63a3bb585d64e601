add_library(erlvlm_reward STATIC
  config.cc sampler.cc example_dataset.cc        # no torch
  rating_model.cc ensemble.cc trainer.cc dataset.cc archive_file.cc
  cpu_memory.cc                                  # c10 only
  conv_infer_kernel.cc conv_grad_kernel.cc float_isa.cc)  # no torch
target_link_libraries(erlvlm_reward PUBLIC erlvlm_core ${TORCH_LIBRARIES} PRIVATE ${CMAKE_DL_LIBS})
# libtorch's headers dominate compile time: precompile them once for the module's torch files.
set_source_files_properties(config.cc sampler.cc example_dataset.cc cpu_memory.cc conv_infer_kernel.cc conv_grad_kernel.cc float_isa.cc PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
target_precompile_headers(erlvlm_reward PRIVATE <torch/torch.h>)
