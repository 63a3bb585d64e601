#include "first_conv_kernel.h"

#include <immintrin.h>

#include <algorithm>

#include "erlvlm/core/error.h"

namespace erlvlm::reward::kernels {

namespace {
constexpr int64_t kGroup = 3;  // members per pass: 3 x 8 accumulators + 3 weights fit 32 registers
constexpr int64_t kBlock = 8;  // output pixels of a row per pass

int64_t out_size(int64_t in, int64_t kernel, int64_t stride) { return in < kernel ? 0 : (in - kernel) / stride + 1; }

struct Geometry {
  int64_t row_stride;    // elements from one input row to the next
  int64_t pixel_step;    // elements from one output pixel's input window to the next
  int64_t kernel;        // kernel rows
  int64_t full_pairs;    // whole input pairs per kernel row
  int64_t row_pairs;     // full_pairs, plus a half pair (a last, single input) for odd rows
  int64_t members;       // members in the weight layout
};

// P output pixels of one row, members m0..m0+M-1: each input pair is broadcast once and
// multiplied with every member's 16 filters (vdpbf16ps: two products per float lane).
template <int M, int P>
__attribute__((target("avx512f,avx512bw,avx512bf16"), always_inline)) inline void conv_block(
    const uint16_t* window, const Geometry& g, const uint32_t* pairs, const float* bias, int64_t m0,
    uint16_t* const* out, int64_t out_offset) {
  __m512 acc[P][M];
#pragma GCC unroll 8
  for (int i = 0; i < P; ++i)
#pragma GCC unroll 3
    for (int m = 0; m < M; ++m) acc[i][m] = _mm512_loadu_ps(bias + 16 * (m0 + m));
  for (int64_t ky = 0; ky < g.kernel; ++ky) {
    const uint16_t* row = window + ky * g.row_stride;
    const uint32_t* w = pairs + (ky * g.row_pairs * g.members + m0) * 16;
    for (int64_t p = 0; p < g.row_pairs; ++p, w += g.members * 16) {
      __m512bh wv[M];
#pragma GCC unroll 3
      for (int m = 0; m < M; ++m) wv[m] = (__m512bh)_mm512_loadu_si512(w + 16 * m);
      const bool half = p == g.full_pairs;  // only the row's last input: never read past it
#pragma GCC unroll 8
      for (int i = 0; i < P; ++i) {
        const uint16_t* at = row + i * g.pixel_step + 2 * p;
        uint32_t pair;
        if (half) pair = at[0];
        else std::memcpy(&pair, at, sizeof pair);
        const __m512bh a = (__m512bh)_mm512_set1_epi32(static_cast<int>(pair));
#pragma GCC unroll 3
        for (int m = 0; m < M; ++m) acc[i][m] = _mm512_dpbf16_ps(acc[i][m], a, wv[m]);
      }
    }
  }
  const __m512 zero = _mm512_setzero_ps();
#pragma GCC unroll 8
  for (int i = 0; i < P; ++i)
#pragma GCC unroll 3
    for (int m = 0; m < M; ++m) {
      const __m256bh r = _mm512_cvtneps_pbh(_mm512_max_ps(acc[i][m], zero));
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(out[m0 + m] + out_offset + 16 * i), (__m256i)r);
    }
}

template <int M>
__attribute__((target("avx512f,avx512bw,avx512bf16"))) void conv_rows(
    const uint16_t* images, int64_t n, int64_t height, int64_t width, int64_t channels, int64_t stride,
    const Geometry& g, const uint32_t* pairs, const float* bias, int64_t m0, uint16_t* const* out) {
  const int64_t oh = out_size(height, g.kernel, stride), ow = out_size(width, g.kernel, stride);
  for (int64_t img = 0; img < n; ++img)
    for (int64_t oy = 0; oy < oh; ++oy) {
      const uint16_t* row = images + ((img * height + oy * stride) * width) * channels;
      const int64_t out_row = (img * oh + oy) * ow * 16;
      int64_t ox = 0;
      for (; ox + kBlock <= ow; ox += kBlock)
        conv_block<M, kBlock>(row + ox * g.pixel_step, g, pairs, bias, m0, out, out_row + 16 * ox);
      for (; ox < ow; ++ox) conv_block<M, 1>(row + ox * g.pixel_step, g, pairs, bias, m0, out, out_row + 16 * ox);
    }
}
}  // namespace

void FirstConvBf16::pack(const std::vector<const float*>& weights, const std::vector<const float*>& biases,
                         int64_t channels, int64_t kernel, int64_t stride) {
  if (weights.empty() || weights.size() != biases.size() || channels < 1 || kernel < 1 || stride < 1)
    throw Error("internal: bad first-convolution shape");
  channels_ = channels, kernel_ = kernel, stride_ = stride;
  members_ = static_cast<int64_t>(weights.size());
  const int64_t row_inputs = kernel * channels, row_pairs = (row_inputs + 1) / 2;
  pairs_.assign(kernel * row_pairs * members_ * kFilters, 0);
  bias_.assign(members_ * kFilters, 0.0f);
  auto rounded = [](float v) {
    const uint32_t bits = static_cast<uint32_t>(bf16_bits(v)) << 16;
    float f;
    std::memcpy(&f, &bits, sizeof f);
    return f;
  };
  for (int64_t m = 0; m < members_; ++m)
    for (int64_t f = 0; f < kFilters; ++f) {
      bias_[m * kFilters + f] = rounded(biases[m][f]);
      for (int64_t ky = 0; ky < kernel; ++ky)
        for (int64_t p = 0; p < row_pairs; ++p) {
          uint32_t pair = 0;
          for (int64_t half = 0; half < 2; ++half) {
            const int64_t j = 2 * p + half;  // input j of the row: pixel kx = j / channels, channel j % channels
            if (j >= row_inputs) break;
            const int64_t kx = j / channels, c = j % channels;
            const float w = weights[m][((f * channels + c) * kernel + ky) * kernel + kx];
            pair |= static_cast<uint32_t>(bf16_bits(w)) << (16 * half);
          }
          pairs_[((ky * row_pairs + p) * members_ + m) * kFilters + f] = pair;
        }
    }
}

int64_t FirstConvBf16::output_size(int64_t input_size) const { return out_size(input_size, kernel_, stride_); }

void FirstConvBf16::run(const uint16_t* images, int64_t n, int64_t height, int64_t width,
                        uint16_t* const* out) const {
  if (members_ == 0) throw Error("internal: first convolution not packed");
  if (output_size(height) < 1 || output_size(width) < 1) throw Error("internal: image smaller than the first kernel");
  const int64_t row_inputs = kernel_ * channels_;
  const Geometry g{width * channels_, stride_ * channels_, kernel_, row_inputs / 2, (row_inputs + 1) / 2, members_};
  for (int64_t m0 = 0; m0 < members_; m0 += kGroup) {
    const int64_t group = std::min(kGroup, members_ - m0);
    auto rows = group == 3 ? conv_rows<3> : group == 2 ? conv_rows<2> : conv_rows<1>;
    rows(images, n, height, width, channels_, stride_, g, pairs_.data(), bias_.data(), m0, out);
  }
}

}  // namespace erlvlm::reward::kernels
