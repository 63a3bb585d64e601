// The weight-gradient loops at AVX-512's width: up to 4 blocks of 16 filters a tile.
#include <immintrin.h>

#include "conv_grad_isa.h"
#include "kernel_level.h"

namespace erlvlm::reward::kernels::avx512 {

namespace {
template <int M, int R>
ERLVLM_AVX512_TARGET void accumulate(const Image& im, int64_t oy0, int64_t oy1, int64_t offset, int64_t b0,
                                     float* acc_rows) {
  __m512 acc[R][M];
#pragma GCC unroll 24
  for (int r = 0; r < R; ++r)
#pragma GCC unroll 4
    for (int m = 0; m < M; ++m) acc[r][m] = _mm512_loadu_ps(acc_rows + r * im.filters + 16 * (b0 + m));
  for (int64_t oy = oy0; oy < oy1; ++oy) {
    const float* xrow = im.x + oy * im.row_stride + offset;
    const float* dyrow = im.dy + (oy - oy0) * im.ow * im.filters + 16 * b0;
    for (int64_t ox = 0; ox < im.ow; ++ox) {
      __m512 g[M];
#pragma GCC unroll 4
      for (int m = 0; m < M; ++m) g[m] = _mm512_loadu_ps(dyrow + ox * im.filters + 16 * m);
      const float* xp = xrow + ox * im.pixel_step;
#pragma GCC unroll 24
      for (int r = 0; r < R; ++r) {
        const __m512 v = _mm512_set1_ps(xp[r]);
#pragma GCC unroll 4
        for (int m = 0; m < M; ++m) acc[r][m] = _mm512_fmadd_ps(v, g[m], acc[r][m]);
      }
    }
  }
#pragma GCC unroll 24
  for (int r = 0; r < R; ++r)
#pragma GCC unroll 4
    for (int m = 0; m < M; ++m) _mm512_storeu_ps(acc_rows + r * im.filters + 16 * (b0 + m), acc[r][m]);
}

// The widest tile of R inputs that divides a kernel row with R x M accumulators at most 24.
template <int M>
Accumulate pick(int64_t row_len, int64_t* r) {
  constexpr int kMax = 24 / M;
#define ERLVLM_TRY(R)                               \
  if ((R) <= kMax && row_len % (R) == 0) {          \
    *r = (R);                                       \
    return &accumulate<M, ((R) <= kMax ? (R) : 1)>; \
  }
  ERLVLM_TRY(24)
  ERLVLM_TRY(16) ERLVLM_TRY(15) ERLVLM_TRY(12) ERLVLM_TRY(8) ERLVLM_TRY(6) ERLVLM_TRY(5) ERLVLM_TRY(4) ERLVLM_TRY(3)
      ERLVLM_TRY(2)
#undef ERLVLM_TRY
          * r = 1;
  return &accumulate<M, 1>;
}

ERLVLM_AVX512_TARGET void add_rows(const float* dy, int64_t pixels, int64_t filters, float* db) {
  for (int64_t f = 0; f < filters; f += 16) {
    __m512 s = _mm512_loadu_ps(db + f);
    for (int64_t p = 0; p < pixels; ++p) s = _mm512_add_ps(s, _mm512_loadu_ps(dy + p * filters + f));
    _mm512_storeu_ps(db + f, s);
  }
}
ERLVLM_AVX512_TARGET void relu_gradient(const float* dy, const float* relu_out, int64_t count, float* to) {
  const __m512 zero = _mm512_setzero_ps();
  for (int64_t i = 0; i < count; i += 16) {
    const __mmask16 pass = _mm512_cmp_ps_mask(_mm512_loadu_ps(relu_out + i), zero, _CMP_NLE_UQ);
    _mm512_storeu_ps(to + i, _mm512_maskz_loadu_ps(pass, dy + i));
  }
}

Accumulate pick_group(int64_t group, int64_t row_len, int64_t* r) {
  return group == 4 ? pick<4>(row_len, r) : group == 2 ? pick<2>(row_len, r) : pick<1>(row_len, r);
}
}  // namespace

const GradLoops kGradLoops{&pick_group, &add_rows, &relu_gradient, 4};

}  // namespace erlvlm::reward::kernels::avx512
