#include "conv_grad_kernel.h"

#include <immintrin.h>

#include <algorithm>
#include <vector>

#include "conv_shape.h"
#include "float_isa.h"
#include "erlvlm/core/aligned_vector.h"
#include "erlvlm/core/error.h"

namespace erlvlm::reward::kernels {

namespace {

struct Image {
  const float* x;   // one image [height][width][channels]
  const float* dy;  // its output gradient from output row oy0 on: [oy1 - oy0][ow][filters]
  int64_t oh, ow, row_stride, pixel_step, filters;
};

// The sums of x[window + offset + r] * dy[pixel][16 (b0 + m) ..] over output rows [oy0, oy1),
// added to acc[r][16 (b0 + m) ..] (rows of `filters`): R window inputs of one kernel row (the
// contiguous kx, channel run) against M blocks of 16 filters, R x M accumulators in registers.
template <int M, int R>
__attribute__((target("avx512f"))) void accumulate(const Image& im, int64_t oy0, int64_t oy1, int64_t offset,
                                                   int64_t b0, float* acc_rows) {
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

using Accumulate = void (*)(const Image&, int64_t, int64_t, int64_t, int64_t, float*);

// The widest tile of R inputs that divides a kernel row (so that no tile crosses into the next
// image row) with R x M accumulators at most 24.
template <int M>
Accumulate pick(int64_t row_len, int64_t* r) {
  constexpr int kMax = 24 / M;
#define ERLVLM_TRY(R)                              \
  if ((R) <= kMax && row_len % (R) == 0) {         \
    *r = (R);                                      \
    return &accumulate<M, ((R) <= kMax ? (R) : 1)>; \
  }
  ERLVLM_TRY(24) ERLVLM_TRY(16) ERLVLM_TRY(15) ERLVLM_TRY(12) ERLVLM_TRY(8) ERLVLM_TRY(6) ERLVLM_TRY(5)
  ERLVLM_TRY(4) ERLVLM_TRY(3) ERLVLM_TRY(2)
#undef ERLVLM_TRY
  *r = 1;
  return &accumulate<M, 1>;
}

// db[f] += the sum of `pixels` rows of dy.
__attribute__((target("avx512f"))) void add_rows(const float* dy, int64_t pixels, int64_t filters, float* db) {
  for (int64_t f = 0; f < filters; f += 16) {
    __m512 s = _mm512_loadu_ps(db + f);
    for (int64_t p = 0; p < pixels; ++p) s = _mm512_add_ps(s, _mm512_loadu_ps(dy + p * filters + f));
    _mm512_storeu_ps(db + f, s);
  }
}
// The gradient through a ReLU, of `count` values (a multiple of 16: whole rows of filters): dy
// where the ReLU's output is positive (or NaN, as torch's threshold_backward), 0 elsewhere.
__attribute__((target("avx512f"))) void relu_gradient(const float* dy, const float* relu_out, int64_t count,
                                                      float* to) {
  const __m512 zero = _mm512_setzero_ps();
  for (int64_t i = 0; i < count; i += 16) {
    const __mmask16 pass = _mm512_cmp_ps_mask(_mm512_loadu_ps(relu_out + i), zero, _CMP_NLE_UQ);
    _mm512_storeu_ps(to + i, _mm512_maskz_loadu_ps(pass, dy + i));
  }
}

// The same loops for CPUs with AVX2 and FMA but no AVX-512: 16 registers of 8 lanes, so a tile
// is R <= 6 inputs against one block of 16 filters (two vectors): 2R accumulators, two
// gradient vectors and the broadcast input.
namespace avx2 {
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

// The widest tile of at most 6 inputs that divides a kernel row.
Accumulate pick(int64_t row_len, int64_t* r) {
  for (int64_t width = 6; width > 1; --width)
    if (row_len % width == 0) {
      *r = width;
      switch (width) {
        case 6: return &accumulate<6>;
        case 5: return &accumulate<5>;
        case 4: return &accumulate<4>;
        case 3: return &accumulate<3>;
        default: return &accumulate<2>;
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

// The input gradient of R input pixels (any R <= 6; `step` floats apart in dx) for one block of
// 16 input channels, over `taps` kernel taps: dx[r] = the sum over taps t and filters f of
// dy_row(t, r)[f] * w[t][f][c0 ..], dy_row(t, r) being the output gradient at offset
// offsets[6t + r] of the image's, the pixel whose window puts input pixel r under tap t (a row
// of zeros where none does: offset -1), and w[t] that tap's [filter][channel] weights. The sums
// stay in 2R registers across the taps and are stored once.
template <int R>
ERLVLM_AVX2_TARGET void gather_pixels(const float* image_dy, const int64_t* offsets, const float* const* w,
                                      int64_t taps, int64_t c0, int64_t filters, int64_t channels, const float* zeros,
                                      float* dx, int64_t step) {
  __m256 lo[R], hi[R];
#pragma GCC unroll 6
  for (int r = 0; r < R; ++r) lo[r] = hi[r] = _mm256_setzero_ps();
  for (int64_t t = 0; t < taps; ++t) {
    const float* rows[R];
#pragma GCC unroll 6
    for (int r = 0; r < R; ++r) rows[r] = offsets[6 * t + r] >= 0 ? image_dy + offsets[6 * t + r] : zeros;
    const float* wt = w[t] + c0;
    for (int64_t f = 0; f < filters; ++f) {
      const __m256 w_lo = _mm256_load_ps(wt + f * channels), w_hi = _mm256_load_ps(wt + f * channels + 8);
#pragma GCC unroll 6
      for (int r = 0; r < R; ++r) {
        const __m256 g = _mm256_broadcast_ss(rows[r] + f);
        lo[r] = _mm256_fmadd_ps(g, w_lo, lo[r]);
        hi[r] = _mm256_fmadd_ps(g, w_hi, hi[r]);
      }
    }
  }
#pragma GCC unroll 6
  for (int r = 0; r < R; ++r) {
    _mm256_storeu_ps(dx + r * step, lo[r]);
    _mm256_storeu_ps(dx + r * step + 8, hi[r]);
  }
}
using GatherPixels = void (*)(const float*, const int64_t*, const float* const*, int64_t, int64_t, int64_t, int64_t,
                              const float*, float*, int64_t);
constexpr GatherPixels kGatherPixels[] = {nullptr,           &gather_pixels<1>, &gather_pixels<2>, &gather_pixels<3>,
                                          &gather_pixels<4>, &gather_pixels<5>, &gather_pixels<6>};
}  // namespace avx2
}  // namespace

bool conv_weight_grad_available() { return float_loops_available(); }

void conv_weight_grad(const float* x, const float* dy, int64_t n, int64_t height, int64_t width, int64_t channels,
                      int64_t filters, int64_t kernel, int64_t stride, float* dw, float* db, const float* relu_out,
                      float* relu_dy) {
  if (!conv_weight_grad_available()) throw Error("internal: the convolution gradient kernel needs AVX-512 or AVX2");
  if (filters < 16 || filters % 16 != 0 || channels < 1 || kernel < 1 || stride < 1)
    throw Error("internal: bad convolution gradient shape");
  const int64_t oh = conv_output_size(height, kernel, stride), ow = conv_output_size(width, kernel, stride);
  const int64_t row_len = kernel * channels, inputs = kernel * row_len, blocks = filters / 16;
  // Sums in [input][filter] order (a tile's accumulators are rows of it), transposed at the end.
  thread_local CacheAlignedVector<float> sums;
  sums.assign(static_cast<size_t>(inputs * filters), 0.0f);
  const bool avx512 = float_loops_avx512();
  const int64_t group = !avx512 ? 1 : blocks % 4 == 0 ? 4 : blocks % 2 == 0 ? 2 : 1;
  int64_t tile = 1;
  const Accumulate fn = !avx512      ? avx2::pick(row_len, &tile)
                        : group == 4 ? pick<4>(row_len, &tile)
                        : group == 2 ? pick<2>(row_len, &tile)
                                     : pick<1>(row_len, &tile);
  const auto through_relu = avx512 ? relu_gradient : avx2::relu_gradient;
  const auto add_bias_rows = avx512 ? add_rows : avx2::add_rows;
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
        through_relu(dy + at, relu_out + at, count, through);
        band_grad = through;
      }
      const Image im{x + i * height * width * channels, band_grad, oh, ow, stride * width * channels, stride * channels,
                     filters};
      for (int64_t ky = 0; ky < kernel; ++ky)
        for (int64_t j0 = 0; j0 < row_len; j0 += tile)
          for (int64_t b0 = 0; b0 < blocks; b0 += group)
            fn(im, oy0, oy1, ky * width * channels + j0, b0, sums.data() + (ky * row_len + j0) * filters);
      add_bias_rows(band_grad, (oy1 - oy0) * ow, filters, db);  // the band, still cached
    }
  }
  for (int64_t k = 0; k < inputs; ++k)
    for (int64_t f = 0; f < filters; ++f) dw[f * inputs + k] = sums[k * filters + f];
}

bool conv_input_grad_available() { return float_loops_available() && !float_loops_avx512(); }

void conv_input_grad(const float* dy, const float* weight, int64_t n, int64_t height, int64_t width,
                     int64_t channels, int64_t filters, int64_t kernel, int64_t stride, float* dx) {
  if (!conv_input_grad_available()) throw Error("internal: the input gradient kernel runs on AVX2 CPUs without AVX-512");
  if (channels < 16 || channels % 16 != 0 || filters < 1 || kernel < 1 || stride < 1)
    throw Error("internal: bad input gradient shape");
  const int64_t oh = conv_output_size(height, kernel, stride), ow = conv_output_size(width, kernel, stride);
  const int64_t taps = kernel * kernel, image = height * width * channels;
  // The weights as [tap][filter][channel]: a filter's channels under a tap are whole vectors.
  thread_local CacheAlignedVector<float> packed;
  packed.resize(static_cast<size_t>(taps * filters * channels));
  for (int64_t f = 0; f < filters; ++f)
    for (int64_t c = 0; c < channels; ++c)
      for (int64_t t = 0; t < taps; ++t) packed[(t * filters + f) * channels + c] = weight[(f * channels + c) * taps + t];
  thread_local std::vector<float> zeros;
  zeros.assign(static_cast<size_t>(filters), 0.0f);
  // Input pixels x = rho, rho + stride, ... of a row are reached by the same taps (kx = rho,
  // rho + stride, ...; ky by the row), from consecutive output pixels: tiles of 6 of them. Every
  // image has the same tiles, so their taps and output-gradient offsets are listed once a call.
  struct Tile {
    int64_t out, pixels, taps, first;  // dx offset, pixels (<= 6), taps, its first tap's entry
  };
  std::vector<Tile> tiles;
  std::vector<int64_t> offsets;  // 6 a tap: output-gradient rows in the image's, -1: none
  std::vector<const float*> tap_weights;
  for (int64_t y = 0; y < height; ++y)
    for (int64_t rho = 0; rho < std::min(stride, width); ++rho) {
      const int64_t count = (width - rho + stride - 1) / stride;
      for (int64_t j0 = 0; j0 < count; j0 += 6) {
        Tile tile{(y * width + rho + j0 * stride) * channels, std::min<int64_t>(6, count - j0), 0,
                  static_cast<int64_t>(tap_weights.size())};
        for (int64_t ky = y % stride; ky < kernel && ky <= y; ky += stride) {
          const int64_t oy = (y - ky) / stride;
          if (oy >= oh) continue;
          for (int64_t kx = rho; kx < kernel; kx += stride) {
            const int64_t shift = (kx - rho) / stride;  // pixel j's output column: j - shift
            for (int64_t r = 0; r < 6; ++r) {
              const int64_t ox = j0 + r - shift;
              offsets.push_back(r < tile.pixels && ox >= 0 && ox < ow ? (oy * ow + ox) * filters : -1);
            }
            tap_weights.push_back(packed.data() + (ky * kernel + kx) * filters * channels);
            ++tile.taps;
          }
        }
        tiles.push_back(tile);
      }
    }
  for (int64_t i = 0; i < n; ++i) {
    const float* image_dy = dy + i * oh * ow * filters;
    float* image_dx = dx + i * image;
    for (const Tile& t : tiles)
      for (int64_t c0 = 0; c0 < channels; c0 += 16)
        avx2::kGatherPixels[t.pixels](image_dy, offsets.data() + 6 * t.first, tap_weights.data() + t.first, t.taps, c0,
                                      filters, channels, zeros.data(), image_dx + t.out + c0, stride * channels);
  }
}

}  // namespace erlvlm::reward::kernels
