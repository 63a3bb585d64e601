// The inference loops at AVX-512's width: bf16 dot products (vdpbf16ps) or float FMAs, up to
// 4 blocks of 16 filters a pass (conv_infer_kernel.h says why they are by hand).
#include <immintrin.h>

#include <algorithm>
#include <cstring>

#include "conv_infer_isa.h"
#include "conv_shape.h"
#include "kernel_level.h"

namespace erlvlm::reward::kernels::avx512 {

namespace {
constexpr int64_t kMaxGroup = 4;  // blocks of 16 filters per pass

// Output pixels of a row per pass for M blocks: M x P accumulators + M weights fit the 32
// registers. With the pixel step known only at run time the compiler keeps one address
// register per pixel, so one block (16 filters) runs 8 a pass: 12 reached 31-53 GFLOP/s on the
// Intel VM, 8 57-68 (BM_ConvLayer layer:0, best of 7, alternating). Where the step is fixed at
// compile time (the nets' own layers, rows_for) one register and constant offsets address them
// all, and one block runs 16.
constexpr int pixels_per_pass(int blocks) { return blocks >= 4 ? 6 : blocks == 3 ? 8 : blocks == 2 ? 12 : 8; }
constexpr int pixels_per_pass(int blocks, int fixed_step) {
  return blocks == 1 && fixed_step > 0 ? 16 : pixels_per_pass(blocks);
}

// P output pixels of one row, blocks b0..b0+M-1: each input unit is broadcast once and
// multiplied with every block's 16 filters. out[b] points at block b's first output pixel
// of the row's pass. PS: the pixel step (g.pixel_step) when fixed at compile time, else 0.
template <typename T, int M, int P, int PS>
ERLVLM_AVX512_TARGET __attribute__((always_inline)) inline void conv_block(
    const T* window, const Geometry& g, const Unit<T>* units, const float* bias, int64_t b0, T* const* out,
    int64_t out_offset) {
  __m512 acc[P][M];
#pragma GCC unroll 16
  for (int i = 0; i < P; ++i)
#pragma GCC unroll 4
    for (int m = 0; m < M; ++m) acc[i][m] = _mm512_loadu_ps(bias + 16 * (b0 + m));
  for (int64_t ky = 0; ky < g.kernel; ++ky) {
    const T* row = window + ky * g.row_stride;
    const Unit<T>* w = units + (ky * g.row_units * g.blocks + b0) * 16;
    for (int64_t u = 0; u < g.row_units; ++u, w += g.blocks * 16) {
      if constexpr (ConvRelu<T>::kBf16) {
        __m512bh wv[M];
#pragma GCC unroll 4
        for (int m = 0; m < M; ++m) wv[m] = (__m512bh)_mm512_loadu_si512(w + 16 * m);
        const bool half = u == g.full_units;  // only the row's last input: never read past it
#pragma GCC unroll 16
        for (int i = 0; i < P; ++i) {
          const uint16_t* at = row + i * (PS ? PS : g.pixel_step) + 2 * u;
          uint32_t pair;
          if (half) pair = at[0];
          else std::memcpy(&pair, at, sizeof pair);
          const __m512bh a = (__m512bh)_mm512_set1_epi32(static_cast<int>(pair));
#pragma GCC unroll 4
          for (int m = 0; m < M; ++m) acc[i][m] = _mm512_dpbf16_ps(acc[i][m], a, wv[m]);
        }
      } else {
        __m512 wv[M];
#pragma GCC unroll 4
        for (int m = 0; m < M; ++m) wv[m] = _mm512_loadu_ps(w + 16 * m);
#pragma GCC unroll 16
        for (int i = 0; i < P; ++i) {
          const __m512 a = _mm512_set1_ps(row[i * (PS ? PS : g.pixel_step) + u]);
#pragma GCC unroll 4
          for (int m = 0; m < M; ++m) acc[i][m] = _mm512_fmadd_ps(a, wv[m], acc[i][m]);
        }
      }
    }
  }
  const __m512 zero = _mm512_setzero_ps();
#pragma GCC unroll 16
  for (int i = 0; i < P; ++i)
#pragma GCC unroll 4
    for (int m = 0; m < M; ++m) {
      T* at = out[b0 + m] + out_offset + g.out_stride * i;
      if constexpr (ConvRelu<T>::kBf16) {
        const __m256bh r = _mm512_cvtneps_pbh(_mm512_max_ps(acc[i][m], zero));
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(at), (__m256i)r);
      } else {
        _mm512_storeu_ps(at, _mm512_max_ps(acc[i][m], zero));
      }
    }
}

// The last `count` (< P) pixels of a row, in one pass of exactly that many.
template <typename T, int M, int P, int PS>
ERLVLM_AVX512_TARGET void conv_tail(int64_t count, const T* window, const Geometry& g, const Unit<T>* units,
                                   const float* bias, int64_t b0, T* const* out, int64_t out_offset) {
  if constexpr (P > 0) {
    if (count == P) return conv_block<T, M, P, PS>(window, g, units, bias, b0, out, out_offset);
    conv_tail<T, M, P - 1, PS>(count, window, g, units, bias, b0, out, out_offset);
  }
}

template <typename T, int M, int PS>
ERLVLM_AVX512_TARGET void conv_rows(const T* images, int64_t n, int64_t height, int64_t width, int64_t stride,
                                   const Geometry& g, const Unit<T>* units, const float* bias, int64_t b0,
                                   T* const* out) {
  constexpr int P = pixels_per_pass(M, PS);
  const int64_t oh = conv_output_size(height, g.kernel, stride), ow = conv_output_size(width, g.kernel, stride);
  for (int64_t img = 0; img < n; ++img)
    for (int64_t oy = 0; oy < oh; ++oy) {
      const T* row = images + (img * height + oy * stride) * g.row_stride;
      const int64_t out_row = (img * oh + oy) * g.out_pitch;
      int64_t ox = 0;
      for (; ox + P <= ow; ox += P)
        conv_block<T, M, P, PS>(row + ox * g.pixel_step, g, units, bias, b0, out, out_row + g.out_stride * ox);
      if (ox < ow)
        conv_tail<T, M, P - 1, PS>(ow - ox, row + ox * g.pixel_step, g, units, bias, b0, out,
                                   out_row + g.out_stride * ox);
    }
}

template <typename T>
using RowsFn = decltype(&conv_rows<T, 1, 0>);

// The loops for a group of M blocks. The image nets' layers (ImageRewardNet: pixel steps of 9,
// 32, 64 and 128 elements, in groups of 1 or 3, 2, 4, and 3 and 2 blocks) have their step fixed
// at compile time. Same process, alternating, Intel VM: a fit's conv1 (one block) 38-39 -> 49-52
// GFLOP/s, the inference's conv1 (3 blocks) +6%, conv2 +5-15%, conv3 and conv4 the same.
template <typename T>
RowsFn<T> rows_for(int64_t group, int64_t pixel_step) {
  switch (pixel_step) {
    case 9:
      if (group == 1) return conv_rows<T, 1, 9>;
      if (group == 3) return conv_rows<T, 3, 9>;
      break;
    case 32:
      if (group == 2) return conv_rows<T, 2, 32>;
      break;
    case 64:
      if (group == 4) return conv_rows<T, 4, 64>;
      break;
    case 128:
      if (group == 3) return conv_rows<T, 3, 128>;
      if (group == 2) return conv_rows<T, 2, 128>;
      break;
  }
  return group == 4   ? conv_rows<T, 4, 0>
         : group == 3 ? conv_rows<T, 3, 0>
         : group == 2 ? conv_rows<T, 2, 0>
                      : conv_rows<T, 1, 0>;
}
}  // namespace

template <typename T>
void conv_layer(const T* images, int64_t n, int64_t height, int64_t width, int64_t stride, const Geometry& g,
                const Unit<T>* units, const float* bias, T* const* block_out) {
  // Groups of 3 blocks where their passes of 8 pixels fill the rows and 4 blocks' passes of 6
  // would not: conv4's rows of 8 pixels otherwise end in a pass of 2 that loads 4 weight
  // vectors for 8 products (BM_ConvLayer layer:4). The sums are the same.
  const int64_t ow = conv_output_size(width, g.kernel, stride);
  const int64_t max_group = (ow % pixels_per_pass(4) != 0 && ow % pixels_per_pass(3) == 0) ? 3 : kMaxGroup;
  for (int64_t b0 = 0; b0 < g.blocks; b0 += max_group) {
    const int64_t group = std::min(max_group, g.blocks - b0);
    rows_for<T>(group, g.pixel_step)(images, n, height, width, stride, g, units, bias, b0, block_out);
  }
}

// The linear head, sum_k x[k] w[k] over n (a multiple of 16) activations, in four running sums
// of 16 lanes: one running sum would wait on each add's latency.
template <typename T>
ERLVLM_AVX512_TARGET float head_dot(const T* x, const float* w, int64_t n) {
  __m512 sums[4] = {_mm512_setzero_ps(), _mm512_setzero_ps(), _mm512_setzero_ps(), _mm512_setzero_ps()};
  for (int64_t k = 0; k < n; k += 16) {
    __m512 v;
    if constexpr (ConvRelu<T>::kBf16) {
      const __m256i bits = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(x + k));
      v = _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(bits), 16));
    } else {
      v = _mm512_loadu_ps(x + k);
    }
    auto& sum = sums[(k / 16) % 4];
    sum = _mm512_fmadd_ps(v, _mm512_loadu_ps(w + k), sum);
  }
  return _mm512_reduce_add_ps(_mm512_add_ps(_mm512_add_ps(sums[0], sums[1]), _mm512_add_ps(sums[2], sums[3])));
}

template void conv_layer<uint16_t>(const uint16_t*, int64_t, int64_t, int64_t, int64_t, const Geometry&,
                                   const Unit<uint16_t>*, const float*, uint16_t* const*);
template void conv_layer<float>(const float*, int64_t, int64_t, int64_t, int64_t, const Geometry&, const float*,
                                const float*, float* const*);
template float head_dot<uint16_t>(const uint16_t*, const float*, int64_t);
template float head_dot<float>(const float*, const float*, int64_t);

}  // namespace erlvlm::reward::kernels::avx512
