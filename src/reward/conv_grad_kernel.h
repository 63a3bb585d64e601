#pragma once
// The weight and bias gradients of the image CNN's convolutions in float, by hand (AVX-512 or
// AVX2: kernel_level.h, level() >= level_for(false)). In a reward fit oneDNN 2.6's
// backward_weights ran at well under the CPU's float peak (bench_reward's BM_ConvWeightGrad,
// by_hand 0 against 1); the fit's forward runs by hand too (conv_infer_kernel.h), its input
// gradients on oneDNN. Torch-free.
#include <cstdint>

namespace erlvlm::reward::kernels {

// For a convolution without padding over channels-last float images: x [n][height][width]
// [channels], the output's gradient dy [n][oh][ow][filters] (filters a multiple of 16).
// Writes dw [filters][kernel][kernel][channels] (a channels-last weight's memory order) and
// db [filters]: the sums over every image and output pixel. Runs on the calling thread.
// With relu_out (the output of max(conv + bias, 0), as dy), dy is the gradient of that ReLU's
// output: the gradients are those of the convolution through it, and relu_dy, when given,
// receives the gradient through the ReLU (the convolution's output gradient, for its input
// gradient). Fused, as the band's gradient is in cache: a separate pass streamed three arrays
// of every layer through memory.
void conv_weight_grad(const float* x, const float* dy, int64_t n, int64_t height, int64_t width, int64_t channels,
                      int64_t filters, int64_t kernel, int64_t stride, float* dw, float* db,
                      const float* relu_out = nullptr, float* relu_dy = nullptr);

}  // namespace erlvlm::reward::kernels
