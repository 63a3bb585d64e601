// The image CNN's input: uint8 planar frames -> channels-last float or bfloat16 in [0, 1],
// resized by area where the net reads a smaller size than the frames have (covered_image_size).
#include <ATen/Parallel.h>
#include <immintrin.h>

#include <cmath>
#include <cstdint>
#include <vector>

#include "conv_infer_kernel.h"
#include "kernel_level.h"
#include "erlvlm/core/error.h"
#include "erlvlm/reward/ensemble.h"

namespace erlvlm::reward {

namespace {
constexpr float kScale = 1.0f / 255.0f;  // the same float torch's uint8 * (1.0 / 255) uses

// One image's three colour planes (uint8, `pixels` each) -> interleaved pixels in [0, 1] (the
// channels-last layout), float into `f32` or bfloat16 into `bf16` (the other null). Compiled
// for several x86 levels and picked at load time: the AVX-512 version runs near memory
// bandwidth (bench_reward's BM_ImageInput).
#if defined(__x86_64__) && defined(__GNUC__)
__attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#endif
void planes_to_pixels(const uint8_t* __restrict red, const uint8_t* __restrict green,
                      const uint8_t* __restrict blue, int64_t pixels, float* __restrict f32,
                      uint16_t* __restrict bf16) {
  if (f32) {
    for (int64_t p = 0; p < pixels; ++p) {
      f32[3 * p] = static_cast<float>(red[p]) * kScale;
      f32[3 * p + 1] = static_cast<float>(green[p]) * kScale;
      f32[3 * p + 2] = static_cast<float>(blue[p]) * kScale;
    }
    return;
  }
  for (int64_t p = 0; p < pixels; ++p) {
    bf16[3 * p] = kernels::bf16_bits(static_cast<float>(red[p]) * kScale);
    bf16[3 * p + 1] = kernels::bf16_bits(static_cast<float>(green[p]) * kScale);
    bf16[3 * p + 2] = kernels::bf16_bits(static_cast<float>(blue[p]) * kScale);
  }
}

// An area resize along one axis, from `in` samples to `out` (in / 2 <= out <= in): output o
// covers the input interval [o in / out, (o + 1) in / out), and each input sample that it
// overlaps counts with the overlap's share, so every input sample reaches some output. Three
// taps an output (an interval of at most 2 samples spans at most 3): inputs first[o] + t with
// weight[t][o] (0 past the interval), scaled by `scale`.
constexpr int64_t kTaps = 3;
struct AreaTaps {
  std::vector<int32_t> first;
  std::vector<float> weight[kTaps];
  // For the AVX-512 loop: blocks of 16 outputs, block b's inputs within 32 of base[b] (a block
  // spans at most 15 x 2 + 3 of them), tap t of output o at base[o / 16] + offset[t][o].
  std::vector<int32_t> base, offset[kTaps];
};

AreaTaps area_taps(int64_t in, int64_t out, float scale) {
  AreaTaps a;
  a.first.resize(out);
  for (auto& w : a.weight) w.assign(out, 0.0f);
  for (int64_t o = 0; o < out; ++o) {
    // Boundaries in units of 1 / out: exact integers, so the weights of an output sum to 1.
    const int64_t lo = o * in, hi = (o + 1) * in;
    const int64_t first = std::min(lo / out, in - kTaps);
    a.first[o] = static_cast<int32_t>(first);
    for (int64_t t = 0; t < kTaps; ++t) {
      const int64_t i = first + t, overlap = std::min(hi, (i + 1) * out) - std::max(lo, i * out);
      if (overlap > 0) a.weight[t][o] = static_cast<float>(overlap) / static_cast<float>(in) * scale;
    }
  }
  for (auto& off : a.offset) off.resize(out);
  for (int64_t o = 0; o < out; ++o) {
    if (o % 16 == 0) a.base.push_back(a.first[o]);
    for (int64_t t = 0; t < kTaps; ++t) a.offset[t][o] = a.first[o] + static_cast<int32_t>(t) - a.base.back();
  }
  return a;
}

#if defined(__x86_64__) && defined(__GNUC__)
// The columns' pass at AVX-512's width: each block of 16 outputs picks its taps from two
// vectors of the row with one in-register permute a tap (GCC's generic tuning vectorises no
// gather). `row` is readable 32 floats past base[b] for every block.
__attribute__((target("avx512f"))) void area_columns_avx512(const float* row, const AreaTaps& a, int64_t out,
                                                             float* to) {
  int64_t o = 0;
  for (; o + 16 <= out; o += 16) {
    const float* from = row + a.base[o / 16];
    const __m512 lo = _mm512_loadu_ps(from), hi = _mm512_loadu_ps(from + 16);
    __m512 sum = _mm512_setzero_ps();
    for (int64_t t = 0; t < kTaps; ++t) {
      const __m512 v = _mm512_permutex2var_ps(lo, _mm512_loadu_si512(a.offset[t].data() + o), hi);
      sum = _mm512_fmadd_ps(_mm512_loadu_ps(a.weight[t].data() + o), v, sum);
    }
    _mm512_storeu_ps(to + o, sum);
  }
  for (; o < out; ++o)
    to[o] = a.weight[0][o] * row[a.first[o]] + a.weight[1][o] * row[a.first[o] + 1] + a.weight[2][o] * row[a.first[o] + 2];
}
#endif

// One image's planes [3][side][side] resized to [size][size] by area in both axes, interleaved
// as planes_to_pixels writes them (f32 or bf16, the other null). Rows first (the inner loop
// runs along contiguous input rows), then columns from the row sums.
#if defined(__x86_64__) && defined(__GNUC__)
__attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#endif
void resized_planes_to_pixels(const uint8_t* __restrict planes, int64_t side, int64_t size, const AreaTaps& rows,
                              const AreaTaps& columns, bool avx512, float* __restrict f32, uint16_t* __restrict bf16) {
  const int64_t plane = side * side;
  thread_local std::vector<float> summed, resized;
  summed.resize(side + 32);  // area_columns_avx512 reads up to 32 past a block's base
  resized.resize(3 * size);
  float* __restrict row = summed.data();
  const int32_t* __restrict at = columns.first.data();
  const float *__restrict c0 = columns.weight[0].data(), *__restrict c1 = columns.weight[1].data(),
              *__restrict c2 = columns.weight[2].data();
  for (int64_t oy = 0; oy < size; ++oy) {
    const float w0 = rows.weight[0][oy], w1 = rows.weight[1][oy], w2 = rows.weight[2][oy];
    for (int64_t c = 0; c < 3; ++c) {
      const uint8_t* __restrict r0 = planes + c * plane + rows.first[oy] * side;
      const uint8_t *__restrict r1 = r0 + side, *__restrict r2 = r1 + side;
      for (int64_t x = 0; x < side; ++x)
        row[x] = w0 * static_cast<float>(r0[x]) + w1 * static_cast<float>(r1[x]) + w2 * static_cast<float>(r2[x]);
      float* __restrict out = resized.data() + c * size;
#if defined(__x86_64__) && defined(__GNUC__)
      if (avx512) {
        area_columns_avx512(row, columns, size, out);
        continue;
      }
#endif
      for (int64_t ox = 0; ox < size; ++ox)
        out[ox] = c0[ox] * row[at[ox]] + c1[ox] * row[at[ox] + 1] + c2[ox] * row[at[ox] + 2];
    }
    const float *__restrict red = resized.data(), *__restrict green = red + size, *__restrict blue = green + size;
    const int64_t o = oy * size * 3;
    if (f32) {
      for (int64_t ox = 0; ox < size; ++ox)
        f32[o + 3 * ox] = red[ox], f32[o + 3 * ox + 1] = green[ox], f32[o + 3 * ox + 2] = blue[ox];
    } else {
      for (int64_t ox = 0; ox < size; ++ox) {
        bf16[o + 3 * ox] = kernels::bf16_bits(red[ox]);
        bf16[o + 3 * ox + 1] = kernels::bf16_bits(green[ox]);
        bf16[o + 3 * ox + 2] = kernels::bf16_bits(blue[ox]);
      }
    }
  }
}
}  // namespace

void image_input(const torch::Tensor& images, const int64_t* rows, int64_t first, int64_t count,
                 torch::Tensor& out, bool fill, torch::ScalarType dtype, int64_t size) {
  if (dtype != torch::kFloat32 && dtype != torch::kBFloat16) throw Error("reward net input: float or bfloat16 only");
  if (images.scalar_type() != torch::kUInt8 || images.dim() < 4 || images.size(-3) != 3)
    throw Error("reward net input: expected uint8 images [N, ..., 3, S, S]");
  const int64_t height = images.size(-2), width = images.size(-1), plane = height * width;
  const bool resize = size != 0 && (size != height || size != width);
  if (resize && (height != width || size > height || 2 * size < height))
    throw Error("reward net input: " + std::to_string(height) + "x" + std::to_string(width) +
                " images cannot be resized down to " + std::to_string(size) + " px (square, by at most half)");
  const int64_t out_height = resize ? size : height, out_width = resize ? size : width;
  const int64_t n = images.size(0);
  const int64_t frames_per_row = n == 0 ? 0 : images.numel() / (n * 3 * plane);
  const std::vector<int64_t> shape{count * frames_per_row, 3, out_height, out_width};
  if (!out.defined() || out.scalar_type() != dtype || out.sizes() != shape ||
      !out.is_contiguous(torch::MemoryFormat::ChannelsLast))
    out = torch::empty(shape, torch::TensorOptions().dtype(dtype).memory_format(torch::MemoryFormat::ChannelsLast));
  if (!fill) return;
  for (int64_t i = 0; i < count; ++i) {
    const int64_t row = rows ? rows[first + i] : first + i;
    if (row < 0 || row >= n)
      throw Error("reward net input: row " + std::to_string(row) + " outside 0.." + std::to_string(n - 1));
  }
  const auto source = images.contiguous();
  const uint8_t* in = source.data_ptr<uint8_t>();
  float* f32 = dtype == torch::kFloat32 ? out.data_ptr<float>() : nullptr;
  auto* bf16 = dtype == torch::kBFloat16 ? reinterpret_cast<uint16_t*>(out.data_ptr<at::BFloat16>()) : nullptr;
  AreaTaps row_taps, column_taps;
  if (resize) row_taps = area_taps(height, size, kScale), column_taps = area_taps(width, size, 1.0f);
  const bool avx512 = kernels::level() >= CpuLevel::Avx512;
  const int64_t out_frame = 3 * out_height * out_width;
  at::parallel_for(0, count * frames_per_row, 1, [&](int64_t lo, int64_t hi) {
    for (int64_t k = lo; k < hi; ++k) {
      const int64_t i = k / frames_per_row, frame = k % frames_per_row;
      const int64_t row = rows ? rows[first + i] : first + i;
      const uint8_t* image = in + (row * frames_per_row + frame) * 3 * plane;
      const int64_t at = k * out_frame;
      if (resize)
        resized_planes_to_pixels(image, height, size, row_taps, column_taps, avx512, f32 ? f32 + at : nullptr,
                                 bf16 ? bf16 + at : nullptr);
      else
        planes_to_pixels(image, image + plane, image + 2 * plane, plane, f32 ? f32 + at : nullptr,
                         bf16 ? bf16 + at : nullptr);
    }
  });
}

torch::Tensor image_input(const torch::Tensor& images, const std::vector<int64_t>& rows, int64_t size) {
  torch::Tensor out;
  image_input(images, rows.data(), 0, static_cast<int64_t>(rows.size()), out, true, torch::kFloat32, size);
  return out;
}

}  // namespace erlvlm::reward
