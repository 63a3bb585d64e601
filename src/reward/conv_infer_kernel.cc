#include "conv_infer_kernel.h"

#include <immintrin.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <string>

#include "conv_shape.h"
#include "float_isa.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"

namespace erlvlm::reward::kernels {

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

// Both precisions' loops carry the bf16 target: the float ones use no bf16 instruction (GCC
// emits those only from their intrinsics) and run on CPUs without it.
#define ERLVLM_INFER_TARGET __attribute__((target("avx512f,avx512bw,avx512bf16")))

float bf16_value(uint16_t bits) {
  const uint32_t u = static_cast<uint32_t>(bits) << 16;
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}
// A weight as the precision keeps it.
template <typename T>
float kept(float w) {
  if constexpr (ConvRelu<T>::kBf16) return bf16_value(bf16_bits(w));
  else return w;
}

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

// P output pixels of one row, blocks b0..b0+M-1: each input unit is broadcast once and
// multiplied with every block's 16 filters. out[b] points at block b's first output pixel
// of the row's pass. PS: the pixel step (g.pixel_step) when fixed at compile time, else 0.
template <typename T, int M, int P, int PS>
ERLVLM_INFER_TARGET __attribute__((always_inline)) inline void conv_block(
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
ERLVLM_INFER_TARGET void conv_tail(int64_t count, const T* window, const Geometry& g, const Unit<T>* units,
                                   const float* bias, int64_t b0, T* const* out, int64_t out_offset) {
  if constexpr (P > 0) {
    if (count == P) return conv_block<T, M, P, PS>(window, g, units, bias, b0, out, out_offset);
    conv_tail<T, M, P - 1, PS>(count, window, g, units, bias, b0, out, out_offset);
  }
}

template <typename T, int M, int PS>
ERLVLM_INFER_TARGET void conv_rows(const T* images, int64_t n, int64_t height, int64_t width, int64_t stride,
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

// The linear head, sum_k x[k] w[k] over n (a multiple of 16) activations, in four running sums
// of 16 lanes: one scalar sum waits on each add's latency, ~4 cycles a product (~3% of an
// image's inference on the Intel VM).
template <typename T>
ERLVLM_INFER_TARGET float head_dot(const T* x, const float* w, int64_t n) {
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
#undef ERLVLM_INFER_TARGET

// The float loops for CPUs with AVX2 and FMA but no AVX-512 (AMD's Zen 2 and 3, Intel's client
// cores). With 16 vector registers of 8 lanes a block of 16 filters takes two, so a pass runs
// one block at a time: 6 pixels x 2 accumulators + 2 weights + the broadcast input = 15
// registers, 12 FMAs for 8 loads.
namespace avx2 {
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

ERLVLM_AVX2_TARGET void conv_pixels(const float* images, int64_t n, int64_t height, int64_t width,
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
}  // namespace avx2

}  // namespace

bool inference_kernels_available(bool bf16) {
#if defined(__x86_64__) && defined(__GNUC__)
  return bf16 ? cpu_has_avx512() && cpu_has_native_bf16() : float_loops_available();
#else
  (void)bf16;
  return false;
#endif
}

template <typename T>
void ConvRelu<T>::pack(const std::vector<const float*>& weights, const std::vector<const float*>& biases,
                       int64_t filters, int64_t channels, int64_t kernel, int64_t stride) {
  if (weights.empty() || weights.size() != biases.size() || filters < 16 || filters % 16 != 0 || channels < 1 ||
      kernel < 1 || stride < 1)
    throw Error("internal: bad inference convolution shape");
  filters_ = filters, channels_ = channels, kernel_ = kernel, stride_ = stride;
  banks_ = static_cast<int64_t>(weights.size());
  const int64_t blocks = banks_ * filters / 16;
  const int64_t row_inputs = kernel * channels, row_units = units_per_row(row_inputs);
  units_.assign(kernel * row_units * blocks * 16, 0);
  bias_.assign(blocks * 16, 0.0f);
  for (int64_t bank = 0; bank < banks_; ++bank)
    for (int64_t f = 0; f < filters; ++f) {
      const int64_t lane = bank * filters + f;  // = block * 16 + filter within the block
      bias_[lane] = kept<T>(biases[bank][f]);
      // Input j of a kernel row: pixel kx = j / channels, channel j % channels.
      auto weight = [&](int64_t ky, int64_t j) {
        return weights[bank][((f * channels + j % channels) * kernel + ky) * kernel + j / channels];
      };
      for (int64_t ky = 0; ky < kernel; ++ky)
        for (int64_t u = 0; u < row_units; ++u) {
          auto& slot = units_[(ky * row_units + u) * blocks * 16 + lane];
          if constexpr (kBf16) {
            uint32_t pair = static_cast<uint32_t>(bf16_bits(weight(ky, 2 * u)));
            if (2 * u + 1 < row_inputs) pair |= static_cast<uint32_t>(bf16_bits(weight(ky, 2 * u + 1))) << 16;
            slot = pair;
          } else {
            slot = weight(ky, u);
          }
        }
    }
}

template <typename T>
int64_t ConvRelu<T>::output_size(int64_t input_size) const { return conv_output_size(input_size, kernel_, stride_); }

template <typename T>
void ConvRelu<T>::run(const T* images, int64_t n, int64_t height, int64_t width, T* const* out) const {
  if (banks_ == 0) throw Error("internal: inference convolution not packed");  // before output_size
  run_strided(images, n, height, width, width * channels_, out, 0, output_size(width) * filters_);
}

template <typename T>
void ConvRelu<T>::run_box(const T* image, int64_t height, int64_t width, T* const* out, const Box& box) const {
  if (banks_ == 0) throw Error("internal: inference convolution not packed");
  const int64_t oh = output_size(height), ow = output_size(width);
  if (box.y0 < 0 || box.x0 < 0 || box.y1 > oh || box.x1 > ow || box.y0 >= box.y1 || box.x0 >= box.x1)
    throw Error("internal: convolution box outside the output");
  // The box's windows as an image of their own, whose rows lie a whole input row apart.
  const T* corner = image + (box.y0 * stride_ * width + box.x0 * stride_) * channels_;
  run_strided(corner, 1, (box.y1 - box.y0 - 1) * stride_ + kernel_, (box.x1 - box.x0 - 1) * stride_ + kernel_,
              width * channels_, out, (box.y0 * ow + box.x0) * filters_, ow * filters_);
}

template <typename T>
void ConvRelu<T>::run_strided(const T* images, int64_t n, int64_t height, int64_t width, int64_t row_stride,
                              T* const* out, int64_t out_offset, int64_t out_pitch) const {
  if (output_size(height) < 1 || output_size(width) < 1) throw Error("internal: image smaller than the kernel");
  const int64_t row_inputs = kernel_ * channels_, blocks = banks_ * filters_ / 16, per_bank = filters_ / 16;
  const int64_t full_units = kBf16 ? row_inputs / 2 : row_inputs;  // without a half pair
  const Geometry g{row_stride, stride_ * channels_, kernel_, full_units, units_per_row(row_inputs), blocks,
                   filters_, out_pitch};
  // Each block's first output element; reused, as this runs for every layer of every image.
  thread_local std::vector<T*> block_out;
  block_out.resize(blocks);
  for (int64_t b = 0; b < blocks; ++b) block_out[b] = out[b / per_bank] + out_offset + 16 * (b % per_bank);
  if constexpr (!kBf16) {
    if (!float_loops_avx512())
      return avx2::conv_pixels(images, n, height, width, stride_, g, units_.data(), bias_.data(), block_out.data());
  }
  // Groups of 3 blocks where their passes of 8 pixels fill the rows and 4 blocks' passes of 6
  // would not: conv4's rows of 8 pixels otherwise end in a pass of 2 that loads 4 weight
  // vectors for 8 products (54-68 against 84-86 GFLOP/s on the Intel VM). The sums are the same.
  const int64_t ow = output_size(width);
  const int64_t max_group = (ow % pixels_per_pass(4) != 0 && ow % pixels_per_pass(3) == 0) ? 3 : kMaxGroup;
  for (int64_t b0 = 0; b0 < blocks; b0 += max_group) {
    const int64_t group = std::min(max_group, blocks - b0);
    const auto rows = rows_for<T>(group, g.pixel_step);
    rows(images, n, height, width, stride_, g, units_.data(), bias_.data(), b0, block_out.data());
  }
}

template <typename T>
void ImageNets<T>::pack(const std::vector<Member>& members, int64_t image_size) {
  if (members.empty() || members[0].convs.empty()) throw Error("internal: no inference nets to pack");
  const auto& shape = members[0].convs;
  std::vector<const float*> weights, biases;
  for (const auto& m : members) {
    if (m.convs.size() != shape.size()) throw Error("internal: inference nets of different depths");
    weights.push_back(m.convs[0].weight);
    biases.push_back(m.convs[0].bias);
  }
  first_.pack(weights, biases, shape[0].filters, shape[0].channels, shape[0].kernel, shape[0].stride);
  int64_t side = first_.output_size(image_size);
  sides_ = {side};
  rest_.assign(members.size(), {});
  for (size_t m = 0; m < members.size(); ++m)
    for (size_t l = 1; l < shape.size(); ++l) {
      const auto& layer = members[m].convs[l];
      rest_[m].emplace_back();
      rest_[m].back().pack({layer.weight}, {layer.bias}, layer.filters, layer.channels, layer.kernel, layer.stride);
      if (m == 0) side = rest_[m].back().output_size(side), sides_.push_back(side);
    }
  if (side < 1) throw Error("internal: image too small for the inference nets");
  image_size_ = image_size;
  // The head reads the last activations channels-last: its weights reordered from torch's
  // flatten order (channel, y, x) to (y, x, channel).
  const int64_t channels = shape.back().filters, plane = side * side;
  heads_.assign(members.size(), CacheAlignedVector<float>(channels * plane));
  head_bias_.assign(members.size(), 0.0f);
  for (size_t m = 0; m < members.size(); ++m) {
    for (int64_t c = 0; c < channels; ++c)
      for (int64_t q = 0; q < plane; ++q)
        heads_[m][q * channels + c] = kept<T>(members[m].head_weight[c * plane + q]);
    head_bias_[m] = kept<T>(members[m].head_bias);
  }
  // The reference is kept across new weights; an image of another size has none.
  if (has_reference() && static_cast<int64_t>(reference_image_.size()) != image_size * image_size * first_.channels())
    set_reference(nullptr);
  if (has_reference()) compute_reference();
}

template <typename T>
void ImageNets<T>::rewards(const T* images, int64_t n, int64_t size, float* out, int64_t member_stride) const {
  if (heads_.empty()) throw Error("internal: inference nets not packed");
  if (size != image_size_)
    throw Error("internal: inference nets packed for " + std::to_string(image_size_) + " px images, given " +
                std::to_string(size));
  if (has_reference()) return rewards_against_reference(images, n, out, member_stride);
  for (int64_t i = 0; i < n; ++i) image_rewards(images + i * size * size * first_.channels(), out + i, member_stride);
}

template <typename T>
void ImageNets<T>::image_rewards(const T* image, float* out, int64_t member_stride) const {
  const int64_t members = static_cast<int64_t>(heads_.size());
  // One image's activations, reused from call to call on this thread (fresh pages are dear), on
  // cache lines for the layers' whole-line stores.
  thread_local CacheAlignedVector<T> first, ping, pong;
  thread_local std::vector<T*> first_out;
  first.resize(static_cast<size_t>(members * sides_[0] * sides_[0] * first_.filters()));
  first_out.resize(members);
  for (int64_t m = 0; m < members; ++m) first_out[m] = first.data() + first_offset(m);
  first_.run(image, 1, image_size_, image_size_, first_out.data());
  for (int64_t m = 0; m < members; ++m) {
    const T* in = first_out[m];
    int64_t side = sides_[0];
    for (const auto& layer : rest_[m]) {
      auto& next = in == ping.data() ? pong : ping;
      const int64_t out_side = layer.output_size(side);
      next.resize(static_cast<size_t>(out_side * out_side * layer.filters()));
      T* dst = next.data();
      layer.run(in, 1, side, side, &dst);
      in = dst, side = out_side;
    }
    out[m * member_stride] = member_reward(m, in);
  }
}

template <typename T>
float ImageNets<T>::member_reward(int64_t m, const T* last) const {
  const auto& w = heads_[m];
  const int64_t inputs = static_cast<int64_t>(w.size());
  float sum;
  if constexpr (std::is_same_v<T, float>)
    sum = float_loops_avx512() ? head_dot(last, w.data(), inputs) : avx2::head_dot(last, w.data(), inputs);
  else
    sum = head_dot(last, w.data(), inputs);
  return std::tanh(sum + head_bias_[m]);
}

namespace {
// The outputs of a layer (kernel, stride, `side` outputs a row) whose windows reach the input
// pixels of `in`; empty (y0 >= y1 or x0 >= x1) where none does.
template <typename Box>
Box outputs_reaching(const Box& in, int64_t kernel, int64_t stride, int64_t side) {
  auto first = [&](int64_t v) { return v - kernel + 1 <= 0 ? 0 : (v - kernel + 1 + stride - 1) / stride; };
  auto end = [&](int64_t v) { return std::min(side, (v - 1) / stride + 1); };
  return {first(in.y0), end(in.y1), first(in.x0), end(in.x1)};
}
template <typename Box>
bool empty(const Box& b) { return b.y0 >= b.y1 || b.x0 >= b.x1; }

// The box of pixels where two images [size, size, channels] differ (compared bit for bit);
// false where they are the same.
template <typename T, typename Box>
bool differing_box(const T* a, const T* b, int64_t size, int64_t channels, Box* box) {
  const int64_t row = size * channels;
  const size_t pixel_bytes = static_cast<size_t>(channels) * sizeof(T);
  auto row_differs = [&](int64_t y) { return std::memcmp(a + y * row, b + y * row, row * sizeof(T)) != 0; };
  auto pixel_differs = [&](int64_t y, int64_t x) {
    return std::memcmp(a + y * row + x * channels, b + y * row + x * channels, pixel_bytes) != 0;
  };
  int64_t y0 = 0, y1 = size;
  while (y0 < size && !row_differs(y0)) ++y0;
  if (y0 == size) return false;
  while (!row_differs(y1 - 1)) --y1;
  int64_t x0 = size, x1 = 0;  // each row is searched only outside the columns found so far
  for (int64_t y = y0; y < y1; ++y) {
    for (int64_t x = 0; x < x0; ++x)
      if (pixel_differs(y, x)) x0 = x;
    for (int64_t x = size - 1; x >= x1; --x)
      if (pixel_differs(y, x)) x1 = x + 1;
  }
  *box = {y0, y1, x0, x1};
  return true;
}

// Copies the outputs of `box` from one activation map [side, side, filters] to another.
template <typename T, typename Box>
void copy_box(const T* from, T* to, int64_t side, int64_t filters, const Box& box) {
  for (int64_t y = box.y0; y < box.y1; ++y) {
    const int64_t at = (y * side + box.x0) * filters;
    std::memcpy(to + at, from + at, static_cast<size_t>((box.x1 - box.x0) * filters) * sizeof(T));
  }
}

std::atomic<uint64_t> next_reference_id{1};
}  // namespace

template <typename T>
int64_t ImageNets<T>::first_offset(int64_t m) const {
  return m * sides_[0] * sides_[0] * first_.filters();
}

template <typename T>
void ImageNets<T>::forward_in_place(const T* image, const Box& changed, Activations& acts, float* out,
                                    int64_t member_stride, std::vector<Box>* computed) const {
  const int64_t members = static_cast<int64_t>(heads_.size());
  const Box box1 = outputs_reaching(changed, first_.kernel(), first_.stride(), sides_[0]);
  if (!empty(box1)) {
    thread_local std::vector<T*> first_out;
    first_out.resize(members);
    for (int64_t m = 0; m < members; ++m) first_out[m] = acts.first.data() + first_offset(m);
    first_.run_box(image, image_size_, image_size_, first_out.data(), box1);
  }
  if (computed) computed->push_back(box1);
  for (int64_t m = 0; m < members; ++m) {
    const T* in = acts.first.data() + first_offset(m);
    Box box = box1;
    for (size_t l = 0; l < rest_[m].size(); ++l) {
      const auto& layer = rest_[m][l];
      T* dst = acts.rest[m][l].data();
      // Once no output changes, no later layer's does either.
      if (!empty(box)) box = outputs_reaching(box, layer.kernel(), layer.stride(), sides_[l + 1]);
      if (!empty(box)) layer.run_box(in, sides_[l], sides_[l], &dst, box);
      if (computed) computed->push_back(box);
      in = dst;
    }
    out[m * member_stride] = member_reward(m, in);
  }
}

template <typename T>
void ImageNets<T>::set_reference(const T* image) {
  if (!image) {
    reference_image_.clear();
    reference_ = {};
    return;
  }
  if (heads_.empty()) throw Error("internal: inference nets not packed");
  reference_image_.assign(image, image + image_size_ * image_size_ * first_.channels());
  compute_reference();
}

template <typename T>
void ImageNets<T>::compute_reference() {
  const int64_t members = static_cast<int64_t>(heads_.size());
  reference_.first.assign(static_cast<size_t>(members * sides_[0] * sides_[0] * first_.filters()), T{});
  reference_.rest.assign(members, {});
  for (int64_t m = 0; m < members; ++m)
    for (size_t l = 0; l < rest_[m].size(); ++l)
      reference_.rest[m].emplace_back(static_cast<size_t>(sides_[l + 1] * sides_[l + 1] * rest_[m][l].filters()));
  reference_rewards_.assign(members, 0.0f);
  const Box whole{0, image_size_, 0, image_size_};
  forward_in_place(reference_image_.data(), whole, reference_, reference_rewards_.data(), 1, nullptr);
  reference_id_ = next_reference_id++;
}

template <typename T>
void ImageNets<T>::rewards_against_reference(const T* images, int64_t n, float* out, int64_t member_stride) const {
  const int64_t members = static_cast<int64_t>(heads_.size());
  // This thread's copy of the reference's activations: each image's boxes are computed into
  // it, then copied back from the reference.
  thread_local struct {
    uint64_t id = 0;
    Activations acts;
    std::vector<Box> computed;
  } work;
  if (work.id != reference_id_) work.acts = reference_, work.id = reference_id_;
  const int64_t image_elements = image_size_ * image_size_ * first_.channels();
  for (int64_t i = 0; i < n; ++i) {
    const T* image = images + i * image_elements;
    Box changed;
    if (!differing_box(image, reference_image_.data(), image_size_, first_.channels(), &changed)) {
      for (int64_t m = 0; m < members; ++m) out[m * member_stride + i] = reference_rewards_[m];
      continue;
    }
    // Changes that reach every conv1 output leave nothing to reuse: the plain path, without
    // copying the reference's activations back.
    const Box box1 = outputs_reaching(changed, first_.kernel(), first_.stride(), sides_[0]);
    if (box1.y0 == 0 && box1.x0 == 0 && box1.y1 == sides_[0] && box1.x1 == sides_[0]) {
      image_rewards(image, out + i, member_stride);
      continue;
    }
    work.computed.clear();
    forward_in_place(image, changed, work.acts, out + i, member_stride, &work.computed);
    size_t k = 1;  // computed[0] is box1
    if (!empty(box1))
      for (int64_t m = 0; m < members; ++m)
        copy_box(reference_.first.data() + first_offset(m), work.acts.first.data() + first_offset(m), sides_[0],
                 first_.filters(), box1);
    for (int64_t m = 0; m < members; ++m)
      for (size_t l = 0; l < rest_[m].size(); ++l) {
        const Box& box = work.computed[k++];
        if (!empty(box))
          copy_box(reference_.rest[m][l].data(), work.acts.rest[m][l].data(), sides_[l + 1], rest_[m][l].filters(),
                   box);
      }
  }
}

template class ConvRelu<uint16_t>;
template class ConvRelu<float>;
template class ImageNets<uint16_t>;
template class ImageNets<float>;

}  // namespace erlvlm::reward::kernels
