#include "erlvlm/similarity/preprocess.h"

#include <algorithm>
#include <cmath>

#include "erlvlm/core/error.h"

namespace erlvlm::similarity {

namespace {

// PIL's Resample.c: 8-bit images are filtered with coefficients in fixed point of this many bits.
constexpr int kPrecisionBits = 32 - 8 - 2;

// PIL's bicubic kernel (a = -0.5; support 2).
double bicubic(double x) {
  constexpr double a = -0.5;
  x = std::abs(x);
  if (x < 1.0) return ((a + 2.0) * x - (a + 3.0)) * x * x + 1;
  if (x < 2.0) return (((x - 5) * x + 8) * x - 4) * a;
  return 0.0;
}

// One axis's taps, as PIL's precompute_coeffs and normalize_coeffs_8bpc compute them.
struct Taps {
  int64_t ksize = 0;
  std::vector<int64_t> first, count;  // per output index
  std::vector<int32_t> k;             // [out * ksize]
};

Taps taps(int64_t in_size, int64_t out_size) {
  const double scale = static_cast<double>(in_size) / static_cast<double>(out_size);
  const double filterscale = std::max(scale, 1.0);
  const double support = 2.0 * filterscale, ss = 1.0 / filterscale;
  Taps t;
  t.ksize = static_cast<int64_t>(std::ceil(support)) * 2 + 1;
  t.first.resize(out_size), t.count.resize(out_size);
  t.k.assign(out_size * t.ksize, 0);
  std::vector<double> w(t.ksize);
  for (int64_t o = 0; o < out_size; ++o) {
    const double center = (static_cast<double>(o) + 0.5) * scale;
    const int64_t lo = std::max<int64_t>(static_cast<int64_t>(center - support + 0.5), 0);
    const int64_t hi = std::min<int64_t>(static_cast<int64_t>(center + support + 0.5), in_size);
    const int64_t n = hi - lo;
    double sum = 0;
    for (int64_t x = 0; x < n; ++x) sum += w[x] = bicubic((static_cast<double>(x + lo) - center + 0.5) * ss);
    for (int64_t x = 0; x < n; ++x) {
      const double v = (sum != 0.0 ? w[x] / sum : w[x]) * static_cast<double>(1 << kPrecisionBits);
      t.k[o * t.ksize + x] = static_cast<int32_t>(v < 0 ? v - 0.5 : v + 0.5);
    }
    t.first[o] = lo, t.count[o] = n;
  }
  return t;
}

uint8_t clip8(int32_t v) { return static_cast<uint8_t>(std::clamp<int32_t>(v >> kPrecisionBits, 0, 255)); }

// One pass of a plane along its rows (horizontal) or its columns.
void filter_plane(const uint8_t* in, int64_t in_w, const Taps& t, bool horizontal, int64_t out_h,
                  int64_t out_w, uint8_t* out) {
  for (int64_t y = 0; y < out_h; ++y)
    for (int64_t x = 0; x < out_w; ++x) {
      const int64_t o = horizontal ? x : y;
      const int32_t* k = &t.k[o * t.ksize];
      int32_t acc = 1 << (kPrecisionBits - 1);
      for (int64_t i = 0; i < t.count[o]; ++i) {
        const int64_t src = t.first[o] + i;
        acc += static_cast<int32_t>(horizontal ? in[y * in_w + src] : in[src * in_w + x]) * k[i];
      }
      out[y * out_w + x] = clip8(acc);
    }
}

}  // namespace

std::pair<int64_t, int64_t> resized_size(int64_t h, int64_t w, int64_t size) {
  const int64_t short_side = std::min(h, w), long_side = std::max(h, w);
  // Python's int(size * long / short).
  const auto other = static_cast<int64_t>(static_cast<double>(size * long_side) / static_cast<double>(short_side));
  return w <= h ? std::pair{other, size} : std::pair{size, other};
}

void resize_bicubic(const uint8_t* chw, int64_t h, int64_t w, int64_t out_h, int64_t out_w, uint8_t* out) {
  if (h < 1 || w < 1 || out_h < 1 || out_w < 1) throw Error("internal: resize of an empty frame");
  // PIL: a horizontal pass (when the width changes) into a uint8 image, then a vertical one.
  const Taps across = taps(w, out_w), down = taps(h, out_h);
  std::vector<uint8_t> mid;
  for (int64_t c = 0; c < 3; ++c) {
    const uint8_t* plane = chw + c * h * w;
    uint8_t* dst = out + c * out_h * out_w;
    if (out_w != w) {
      mid.resize(h * out_w);
      filter_plane(plane, w, across, true, h, out_w, mid.data());
      plane = mid.data();
    }
    if (out_h != h)
      filter_plane(plane, out_w, down, false, out_h, out_w, dst);
    else
      std::copy(plane, plane + h * out_w, dst);
  }
}

void preprocess_frames(const uint8_t* chw, int64_t n, int64_t h, int64_t w, const ModelInfo& info, float* out) {
  const int64_t S = info.input_size;
  const auto [rh, rw] = resized_size(h, w, S);
  // torchvision's CenterCrop: int(round((size - S) / 2.0)), Python's round (half to even).
  const int64_t top = static_cast<int64_t>(std::nearbyint(static_cast<double>(rh - S) / 2.0));
  const int64_t left = static_cast<int64_t>(std::nearbyint(static_cast<double>(rw - S) / 2.0));
#pragma omp parallel for schedule(static)
  for (int64_t f = 0; f < n; ++f) {
    std::vector<uint8_t> resized(3 * rh * rw);
    const uint8_t* frame = chw + f * 3 * h * w;
    if (rh != h || rw != w) {
      resize_bicubic(frame, h, w, rh, rw, resized.data());
      frame = resized.data();
    }
    float* dst = out + f * 3 * S * S;
    for (int64_t c = 0; c < 3; ++c)
      for (int64_t y = 0; y < S; ++y)
        for (int64_t x = 0; x < S; ++x) {
          // ToTensor then Normalize, in float as torchvision computes them.
          const float v = static_cast<float>(frame[(c * rh + top + y) * rw + left + x]) / 255.0f;
          dst[(c * S + y) * S + x] = (v - info.mean[c]) / info.std[c];
        }
  }
}

std::vector<int64_t> subsample_indices(int64_t frames, int64_t clip_frames) {
  if (frames < 1) throw Error("internal: an episode without frames");
  std::vector<int64_t> idx(clip_frames);
  for (int64_t i = 0; i < clip_frames; ++i) idx[i] = i * frames / clip_frames;
  return idx;
}

}  // namespace erlvlm::similarity
