#pragma once
// CLIP's preprocessing of a frame (its _transform, for a PIL image): resize the shorter side to S
// with PIL's bicubic filter, centre-crop S x S, scale to [0, 1], normalise per channel. The resize
// is PIL's own arithmetic (8-bit fixed point, horizontal pass then vertical, each rounded to
// uint8), so the model sees the pixels it saw in Python. No torch here.
#include <cstdint>
#include <utility>
#include <vector>

#include "erlvlm/similarity/model_info.h"

namespace erlvlm::similarity {

// torchvision's Resize(S) size of an h x w frame: (out_h, out_w) with the shorter side S.
std::pair<int64_t, int64_t> resized_size(int64_t h, int64_t w, int64_t size);

// PIL's Image.resize((out_w, out_h), BICUBIC) of one CHW uint8 frame into `out` (CHW).
void resize_bicubic(const uint8_t* chw, int64_t h, int64_t w, int64_t out_h, int64_t out_w, uint8_t* out);

// CLIP's transform of `n` CHW uint8 frames of h x w into n x 3 x S x S floats (S = input_size).
void preprocess_frames(const uint8_t* chw, int64_t n, int64_t h, int64_t w, const ModelInfo& info, float* out);

// RoboCLIP's subsampling of an episode's `frames` to `clip_frames`: frame floor(i * frames /
// clip_frames) for i < clip_frames (RoboCLIP's every 4th of 128; a short episode repeats frames).
std::vector<int64_t> subsample_indices(int64_t frames, int64_t clip_frames);

}  // namespace erlvlm::similarity
