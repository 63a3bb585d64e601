#pragma once
// The output size of a convolution without padding, shared by the nets and the hand-written
// kernels (0 when the input is smaller than the kernel).
#include <cstdint>

namespace erlvlm::reward {

inline int64_t conv_output_size(int64_t input, int64_t kernel, int64_t stride) {
  return input < kernel ? 0 : (input - kernel) / stride + 1;
}

}  // namespace erlvlm::reward
