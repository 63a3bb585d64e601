// The weight-gradient loops for CPUs with AVX2 and FMA but no AVX-512: 16 registers of 8
// lanes, so a tile is R <= 6 inputs against one block of 16 filters (two vectors): 2R
// accumulators, two gradient vectors and the broadcast input.
#include <immintrin.h>

#include "conv_grad_isa.h"
#include "kernel_level.h"

namespace erlvlm::reward::kernels::avx2 {

namespace {
template <int R>
ERLVLM_AVX2_TARGET void accumulate(const Image& im, int64_t oy0, int64_t oy1, int64_t offset, int64_t b0,
                                   float* acc_rows) {
  __m256 lo[R], hi[R];
#pragma GCC unroll 6
  for (int r = 0; r < R; ++r) {
    lo[r] = _mm256_loadu_ps(acc_rows + r * im.filters + 16 * b0);
    hi[r] = _mm256_loadu_ps(acc_rows + r * im.filters + 16 * b0 + 8);
  }
  for (int64_t oy = oy0; oy < oy1; ++oy) {
    const float* xrow = im.x + oy * im.row_stride + offset;
    const float* dyrow = im.dy + (oy - oy0) * im.ow * im.filters + 16 * b0;
    for (int64_t ox = 0; ox < im.ow; ++ox) {
      const __m256 g_lo = _mm256_loadu_ps(dyrow + ox * im.filters), g_hi = _mm256_loadu_ps(dyrow + ox * im.filters + 8);
      const float* xp = xrow + ox * im.pixel_step;
#pragma GCC unroll 6
      for (int r = 0; r < R; ++r) {
        const __m256 v = _mm256_broadcast_ss(xp + r);
        lo[r] = _mm256_fmadd_ps(v, g_lo, lo[r]);
        hi[r] = _mm256_fmadd_ps(v, g_hi, hi[r]);
      }
    }
  }
#pragma GCC unroll 6
  for (int r = 0; r < R; ++r) {
    _mm256_storeu_ps(acc_rows + r * im.filters + 16 * b0, lo[r]);
    _mm256_storeu_ps(acc_rows + r * im.filters + 16 * b0 + 8, hi[r]);
  }
}

// The widest tile of at most 6 inputs that divides a kernel row (one block of filters a tile).
Accumulate pick(int64_t, int64_t row_len, int64_t* r) {
  for (int64_t width = 6; width > 1; --width)
    if (row_len % width == 0) {
      *r = width;
      switch (width) {
        case 6:
          return &accumulate<6>;
        case 5:
          return &accumulate<5>;
        case 4:
          return &accumulate<4>;
        case 3:
          return &accumulate<3>;
        default:
          return &accumulate<2>;
      }
    }
  *r = 1;
  return &accumulate<1>;
}

ERLVLM_AVX2_TARGET void add_rows(const float* dy, int64_t pixels, int64_t filters, float* db) {
  for (int64_t f = 0; f < filters; f += 8) {
    __m256 s = _mm256_loadu_ps(db + f);
    for (int64_t p = 0; p < pixels; ++p) s = _mm256_add_ps(s, _mm256_loadu_ps(dy + p * filters + f));
    _mm256_storeu_ps(db + f, s);
  }
}
ERLVLM_AVX2_TARGET void relu_gradient(const float* dy, const float* relu_out, int64_t count, float* to) {
  const __m256 zero = _mm256_setzero_ps();
  for (int64_t i = 0; i < count; i += 8) {
    const __m256 pass = _mm256_cmp_ps(_mm256_loadu_ps(relu_out + i), zero, _CMP_NLE_UQ);
    _mm256_storeu_ps(to + i, _mm256_and_ps(pass, _mm256_loadu_ps(dy + i)));
  }
}
}  // namespace

const GradLoops kGradLoops{&pick, &add_rows, &relu_gradient, 1};

}  // namespace erlvlm::reward::kernels::avx2
