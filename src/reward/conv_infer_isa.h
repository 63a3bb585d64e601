#pragma once
// The inference loops of each instruction set (conv_infer_avx512.cc, conv_infer_avx2.cc), as
// ConvRelu::run_strided and ImageNets call them; conv_infer_kernel.h says what they compute.
#include <cstdint>

#include "conv_infer_kernel.h"
#include "kernel_level.h"

namespace erlvlm::reward::kernels {

struct Geometry {
  int64_t row_stride;    // elements from one input row to the next
  int64_t pixel_step;    // elements from one output pixel's input window to the next
  int64_t kernel;        // kernel rows
  int64_t full_units;    // whole units (inputs, or bf16 input pairs) per kernel row
  int64_t row_units;     // full_units, plus a half pair (a last, single input) for odd bf16 rows
  int64_t blocks;        // blocks of 16 filters in the weight layout
  int64_t out_stride;    // output elements from one pixel to the next (the bank's filters)
  int64_t out_pitch;     // output elements from one row to the next: ow * out_stride, or more in a box
};

template <typename T>
using Unit = typename ConvRelu<T>::Unit;

// float -> bfloat16 -> float: a weight as the bf16 kernels keep it.
float bf16_value(uint16_t bits);

// One layer's outputs: every block of 16 filters (block_out[b]: block b's first output), over
// n images whose rows lie g.row_stride apart. Runs on the calling thread.
namespace avx512 {
template <typename T>
void conv_layer(const T* images, int64_t n, int64_t height, int64_t width, int64_t stride, const Geometry& g,
                const Unit<T>* units, const float* bias, T* const* block_out);
// The linear head, sum_k x[k] w[k] over n (a multiple of 16) activations.
template <typename T>
ERLVLM_AVX512_TARGET float head_dot(const T* x, const float* w, int64_t n);
}  // namespace avx512

namespace avx2 {
void conv_layer(const float* images, int64_t n, int64_t height, int64_t width, int64_t stride, const Geometry& g,
                const float* units, const float* bias, float* const* block_out);
ERLVLM_AVX2_TARGET float head_dot(const float* x, const float* w, int64_t n);
}  // namespace avx2

}  // namespace erlvlm::reward::kernels
