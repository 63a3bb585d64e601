#pragma once
// The weight and bias gradients of the image CNN's convolutions in float, by hand (AVX-512 or
// AVX2).
// In a reward fit oneDNN 2.6's backward_weights took 46% of the convolutions' time, at 36-51%
// of the AMD VM's float peak (conv2 and conv3 the slowest). The fit's forward runs by hand too
// (conv_infer_kernel.h), its input gradients by hand below on AVX2 CPUs. A torch-free
// translation unit: the AVX-512 and AVX2 code is compiled per function (target attributes) and
// reached only where the CPU has one of them (conv_weight_grad_available, float_isa.h).
#include <cstdint>

namespace erlvlm::reward::kernels {

bool conv_weight_grad_available();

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

// The input gradient of such a convolution, by hand on AVX2 CPUs without AVX-512 (AVX-512 CPUs
// keep oneDNN's): conv2-conv4 of the 224 px net at 65 / 76 / 66 GFLOP/s a core on a Zen 2 VM
// against oneDNN's backward_data at 55-56 / 64-67 / 58-59 (bench_reward's BM_ConvInputGrad).
// Each input pixel's gradient is summed in registers over the taps that reach it and stored
// once. dy [n][oh][ow][filters] (the gradient of the convolution's output, after any ReLU),
// weight [filters][channels][kernel][kernel] (torch's layout), channels a multiple of 16;
// writes dx [n][height][width][channels], zero where no window reaches. Runs on the calling
// thread; safe from several at once.
bool conv_input_grad_available();
void conv_input_grad(const float* dy, const float* weight, int64_t n, int64_t height, int64_t width,
                     int64_t channels, int64_t filters, int64_t kernel, int64_t stride, float* dx);

}  // namespace erlvlm::reward::kernels
