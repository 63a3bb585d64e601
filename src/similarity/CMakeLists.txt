# The similarity-score baselines (CLIP score, RoboCLIP) from a user's TorchScript model folder.
add_library(erlvlm_similarity STATIC model_info.cc preprocess.cc  # no torch
            similarity_model.cc)
# Its public headers (erlvlm/similarity/...); a library sees only the headers of what it links.
target_include_directories(erlvlm_similarity PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(erlvlm_similarity PUBLIC erlvlm_core ${TORCH_LIBRARIES})
