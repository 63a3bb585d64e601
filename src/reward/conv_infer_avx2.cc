#include <immintrin.h>

#include <algorithm>
#include <vector>

#include "conv_infer_isa.h"
#include "conv_shape.h"
#include "kernel_level.h"

namespace erlvlm::reward::kernels::avx2 {

// The float loops for CPUs with AVX2 and FMA but no AVX-512 (AMD's Zen 2 and 3, Intel's client
// cores). With 16 vector registers of 8 lanes a block of 16 filters takes two, so a pass runs
// one block at a time: 6 pixels x 2 accumulators + 2 weights + the broadcast input = 15
// registers, 12 FMAs for 8 loads.
constexpr int kPixelsPerPass = 6;

// P output pixels against one block: window[i] is pixel i's input window. The pixels follow
// one another in the image's output order, so they may span rows (rows of 8, conv4's, ran as 6
// + 2 or 4 + 4: 8 accumulators cannot hide the FMAs' latency, 66 GFLOP/s against 83).
// `image` is added to each window: the table of windows is the first image's, made once a call.
template <int P>
ERLVLM_AVX2_TARGET __attribute__((always_inline)) inline void block_pass(const float* const* window, int64_t image,
                                                                         const Geometry& g, const float* w,
                                                                         const float* bias, float* out) {
  __m256 lo[P], hi[P];
#pragma GCC unroll 8
  for (int i = 0; i < P; ++i) lo[i] = _mm256_loadu_ps(bias), hi[i] = _mm256_loadu_ps(bias + 8);
  for (int64_t ky = 0; ky < g.kernel; ++ky) {
    const int64_t row = image + ky * g.row_stride;
    const float* wk = w + ky * g.row_units * g.blocks * 16;
    for (int64_t u = 0; u < g.row_units; ++u, wk += g.blocks * 16) {
      const __m256 w_lo = _mm256_loadu_ps(wk), w_hi = _mm256_loadu_ps(wk + 8);
#pragma GCC unroll 8
      for (int i = 0; i < P; ++i) {
        const __m256 a = _mm256_broadcast_ss(window[i] + row + u);
        lo[i] = _mm256_fmadd_ps(a, w_lo, lo[i]);
        hi[i] = _mm256_fmadd_ps(a, w_hi, hi[i]);
      }
    }
  }
  const __m256 zero = _mm256_setzero_ps();
#pragma GCC unroll 8
  for (int i = 0; i < P; ++i) {
    _mm256_storeu_ps(out + g.out_stride * i, _mm256_max_ps(lo[i], zero));
    _mm256_storeu_ps(out + g.out_stride * i + 8, _mm256_max_ps(hi[i], zero));
  }
}

ERLVLM_AVX2_TARGET void conv_layer(const float* images, int64_t n, int64_t height, int64_t width,
                                    int64_t stride, const Geometry& g, const float* units, const float* bias,
                                    float* const* out) {
  constexpr int P = kPixelsPerPass;
  const int64_t oh = conv_output_size(height, g.kernel, stride), ow = conv_output_size(width, g.kernel, stride);
  const int64_t count = oh * ow;
  // Every output pixel's input window in the first image; the buffer reused from call to call.
  thread_local std::vector<const float*> windows;
  windows.resize(static_cast<size_t>(count));
  for (int64_t oy = 0, p = 0; oy < oh; ++oy)
    for (int64_t ox = 0; ox < ow; ++ox, ++p) windows[p] = images + oy * stride * g.row_stride + ox * g.pixel_step;
  // A band of about a row's pixels runs block by block: its inputs stay in the first-level
  // cache while each block's weights stream past them. Where the output rows lie apart (a
  // box of a larger output, ConvRelu::run_box) a band is one row, as a pass's pixels are
  // stored one after another.
  const bool rows_apart = g.out_pitch != ow * g.out_stride;
  const int64_t band = rows_apart ? ow : std::max<int64_t>(P, (ow + P - 1) / P * P);
  for (int64_t img = 0; img < n; ++img) {
    const int64_t image = img * height * g.row_stride;
    for (int64_t p0 = 0; p0 < count; p0 += band) {
      const int64_t p1 = std::min(count, p0 + band);
      // Where pixel p0's output goes; the band's others follow it.
      const int64_t at = img * oh * g.out_pitch + (rows_apart ? p0 / ow * g.out_pitch : p0 * g.out_stride);
      for (int64_t b = 0; b < g.blocks; ++b) {
        const float* w = units + b * 16;
        const float* bb = bias + b * 16;
        float* o = out[b] + at - p0 * g.out_stride;  // pixel p's output at o + p * out_stride
        int64_t p = p0;
        for (; p + P <= p1; p += P) block_pass<P>(&windows[p], image, g, w, bb, o + g.out_stride * p);
        // The band's last pixels, in one pass of exactly that many.
        switch (p1 - p) {
          case 5: block_pass<5>(&windows[p], image, g, w, bb, o + g.out_stride * p); break;
          case 4: block_pass<4>(&windows[p], image, g, w, bb, o + g.out_stride * p); break;
          case 3: block_pass<3>(&windows[p], image, g, w, bb, o + g.out_stride * p); break;
          case 2: block_pass<2>(&windows[p], image, g, w, bb, o + g.out_stride * p); break;
          case 1: block_pass<1>(&windows[p], image, g, w, bb, o + g.out_stride * p); break;
          default: break;
        }
      }
    }
  }
}

ERLVLM_AVX2_TARGET float head_dot(const float* x, const float* w, int64_t n) {
  __m256 sums[4] = {_mm256_setzero_ps(), _mm256_setzero_ps(), _mm256_setzero_ps(), _mm256_setzero_ps()};
  for (int64_t k = 0; k < n; k += 8) {
    auto& sum = sums[(k / 8) % 4];
    sum = _mm256_fmadd_ps(_mm256_loadu_ps(x + k), _mm256_loadu_ps(w + k), sum);
  }
  const __m256 all = _mm256_add_ps(_mm256_add_ps(sums[0], sums[1]), _mm256_add_ps(sums[2], sums[3]));
  const __m128 half = _mm_add_ps(_mm256_castps256_ps128(all), _mm256_extractf128_ps(all, 1));
  const __m128 quarter = _mm_add_ps(half, _mm_movehl_ps(half, half));
  return _mm_cvtss_f32(_mm_add_ss(quarter, _mm_movehdup_ps(quarter)));
}

}  // namespace erlvlm::reward::kernels::avx2
