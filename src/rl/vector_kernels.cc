#include "vector_kernels.h"

#include <algorithm>
#include <cmath>

#if defined(__x86_64__) && defined(__GNUC__)
#define ERLVLM_VECTOR_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define ERLVLM_VECTOR_CLONES
#endif

namespace erlvlm::rl::kernels {

ERLVLM_VECTOR_CLONES
void add_bias_rows(float* __restrict y, const float* __restrict bias, int64_t rows, int64_t out, bool relu) {
  for (int64_t r = 0; r < rows; ++r) {
    float* row = y + r * out;
    if (relu) {
      for (int64_t j = 0; j < out; ++j) row[j] = std::max(row[j] + bias[j], 0.0f);
    } else {
      for (int64_t j = 0; j < out; ++j) row[j] += bias[j];
    }
  }
}

ERLVLM_VECTOR_CLONES
void relu_mask(float* __restrict grad, const float* __restrict output, int64_t n) {
  for (int64_t i = 0; i < n; ++i) grad[i] = output[i] > 0.0f ? grad[i] : 0.0f;
}

ERLVLM_VECTOR_CLONES
void linear_vector(float* __restrict y, const float* __restrict weight, const float* __restrict bias,
                   const float* __restrict x, int64_t out, int64_t in) {
  constexpr int64_t kLanes = 16;
  const int64_t whole = in - in % kLanes;
  for (int64_t o = 0; o < out; ++o) {
    const float* w = weight + o * in;
    float acc[kLanes] = {};
    for (int64_t i = 0; i < whole; i += kLanes)
      for (int64_t j = 0; j < kLanes; ++j) acc[j] += w[i + j] * x[i + j];
    float sum = bias[o];
    for (int64_t i = whole; i < in; ++i) sum += w[i] * x[i];
    for (int64_t j = 0; j < kLanes; ++j) sum += acc[j];
    y[o] = sum;
  }
}

ERLVLM_VECTOR_CLONES
void adam(float* __restrict w, float* __restrict m, float* __restrict v, const float* __restrict g, int64_t n,
          const AdamScalars& a) {
  for (int64_t k = 0; k < n; ++k) {
    m[k] = m[k] * a.beta1 + a.one_minus_beta1 * g[k];
    v[k] = v[k] * a.beta2 + a.one_minus_beta2 * g[k] * g[k];
    w[k] -= a.step_size * (m[k] / (std::sqrt(v[k]) / a.sqrt_correction2 + a.eps));
  }
}

}  // namespace erlvlm::rl::kernels
