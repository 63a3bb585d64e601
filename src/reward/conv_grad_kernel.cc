// The weight and bias gradients' driver: bands of output rows, tiles of inputs, the loops of
// the instruction set that kernel_level.h chose (conv_grad_avx512.cc, conv_grad_avx2.cc).
#include "conv_grad_kernel.h"

#include <algorithm>
#include <vector>

#include "conv_grad_isa.h"
#include "conv_shape.h"
#include "erlvlm/core/aligned_vector.h"
#include "erlvlm/core/error.h"
#include "kernel_level.h"

namespace erlvlm::reward::kernels {

void conv_weight_grad(const float* x, const float* dy, int64_t n, int64_t height, int64_t width, int64_t channels,
                      int64_t filters, int64_t kernel, int64_t stride, float* dw, float* db, const float* relu_out,
                      float* relu_dy) {
  if (level() < level_for(false)) throw Error("internal: the convolution gradient kernel needs AVX-512 or AVX2");
  if (filters < 16 || filters % 16 != 0 || channels < 1 || kernel < 1 || stride < 1)
    throw Error("internal: bad convolution gradient shape");
  const int64_t oh = conv_output_size(height, kernel, stride), ow = conv_output_size(width, kernel, stride);
  const int64_t row_len = kernel * channels, inputs = kernel * row_len, blocks = filters / 16;
  // Sums in [input][filter] order (a tile's accumulators are rows of it), transposed at the end.
  thread_local CacheAlignedVector<float> sums;
  sums.assign(static_cast<size_t>(inputs * filters), 0.0f);
  const GradLoops& loops = level() >= CpuLevel::Avx512 ? avx512::kGradLoops : avx2::kGradLoops;
  const int64_t group = loops.max_group >= 4 && blocks % 4 == 0 ? 4 : loops.max_group >= 2 && blocks % 2 == 0 ? 2 : 1;
  int64_t tile = 1;
  const Accumulate fn = loops.pick(group, row_len, &tile);
  // A band of output rows at a time (~64 pixels): its output gradient and input rows stay in
  // the core's first-level cache for every tile; whole images did not for conv1 (950 KB).
  const int64_t band = std::max<int64_t>(1, 64 / ow);
  // With a ReLU, a band's gradient through it is made once, where the band's tiles read it:
  // relu_dy when wanted, else a buffer the size of a band.
  thread_local CacheAlignedVector<float> band_dy;
  if (relu_out && !relu_dy) band_dy.resize(static_cast<size_t>(band * ow * filters));
  std::fill(db, db + filters, 0.0f);
  for (int64_t i = 0; i < n; ++i) {
    for (int64_t oy0 = 0; oy0 < oh; oy0 += band) {
      const int64_t oy1 = std::min(oh, oy0 + band), at = (i * oh + oy0) * ow * filters, count = (oy1 - oy0) * ow * filters;
      const float* band_grad = dy + at;
      if (relu_out) {
        float* through = relu_dy ? relu_dy + at : band_dy.data();
        loops.relu_gradient(dy + at, relu_out + at, count, through);
        band_grad = through;
      }
      const Image im{x + i * height * width * channels, band_grad, oh, ow, stride * width * channels, stride * channels,
                     filters};
      for (int64_t ky = 0; ky < kernel; ++ky)
        for (int64_t j0 = 0; j0 < row_len; j0 += tile)
          for (int64_t b0 = 0; b0 < blocks; b0 += group)
            fn(im, oy0, oy1, ky * width * channels + j0, b0, sums.data() + (ky * row_len + j0) * filters);
      loops.add_rows(band_grad, (oy1 - oy0) * ow, filters, db);  // the band, still cached
    }
  }
  for (int64_t k = 0; k < inputs; ++k)
    for (int64_t f = 0; f < filters; ++f) dw[f * inputs + k] = sums[k * filters + f];
}


}  // namespace erlvlm::reward::kernels
