#pragma once
// The weight and bias gradients of the image CNN's convolutions in float, by hand (AVX-512).
// In a reward fit oneDNN 2.6's backward_weights took 46% of the convolutions' time, at 36-51%
// of this CPU's float peak (conv2 and conv3 the slowest); its forward and backward_data stay on
// oneDNN. A torch-free translation unit: the AVX-512 code is compiled per function (target
// attributes) and reached only where the CPU has AVX-512F (conv_weight_grad_available).
#include <cstdint>

namespace erlvlm::reward::kernels {

bool conv_weight_grad_available();

// For a convolution without padding over channels-last float images: x [n][height][width]
// [channels], the output's gradient dy [n][oh][ow][filters] (filters a multiple of 16).
// Writes dw [filters][kernel][kernel][channels] (a channels-last weight's memory order) and
// db [filters]: the sums over every image and output pixel. Runs on the calling thread.
void conv_weight_grad(const float* x, const float* dy, int64_t n, int64_t height, int64_t width, int64_t channels,
                      int64_t filters, int64_t kernel, int64_t stride, float* dw, float* db);

}  // namespace erlvlm::reward::kernels
