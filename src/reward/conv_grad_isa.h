#pragma once
// The weight-gradient loops of each instruction set (conv_grad_avx512.cc, conv_grad_avx2.cc),
// as conv_weight_grad (conv_grad_kernel.cc) drives them.
#include <cstdint>

namespace erlvlm::reward::kernels {

struct Image {
  const float* x;   // one image [height][width][channels]
  const float* dy;  // its output gradient from output row oy0 on: [oy1 - oy0][ow][filters]
  int64_t oh, ow, row_stride, pixel_step, filters;
};

// The sums of x[window + offset + r] * dy[pixel][16 (b0 + m) ..] over output rows [oy0, oy1),
// added to acc[r][16 (b0 + m) ..] (rows of `filters`): R window inputs of one kernel row (the
// contiguous kx, channel run) against M blocks of 16 filters, R x M accumulators in registers.
using Accumulate = void (*)(const Image& im, int64_t oy0, int64_t oy1, int64_t offset, int64_t b0, float* acc_rows);

// The loops of one instruction set. pick: the tile loop for `group` blocks of 16 filters (AVX2:
// always 1) and the widest tile of *r inputs that divides a kernel row (so that no tile crosses
// into the next image row). add_rows: db[f] += the sum of `pixels` rows of dy. relu_gradient:
// the gradient through a ReLU of `count` values (a multiple of 16: whole rows of filters), dy
// where the ReLU's output is positive (or NaN, as torch's threshold_backward), 0 elsewhere.
struct GradLoops {
  Accumulate (*pick)(int64_t group, int64_t row_len, int64_t* r);
  void (*add_rows)(const float* dy, int64_t pixels, int64_t filters, float* db);
  void (*relu_gradient)(const float* dy, const float* relu_out, int64_t count, float* to);
  int64_t max_group;  // blocks of 16 filters a tile may take
};
namespace avx512 {
extern const GradLoops kGradLoops;
}
namespace avx2 {
extern const GradLoops kGradLoops;
}

}  // namespace erlvlm::reward::kernels
