#pragma once
// The SAC update's elementwise loops (sac_gradients.cc), in their own translation unit: it is
// built without torch's precompiled header and with -fno-math-errno (sqrt of a second moment
// never sets errno; without the flag GCC cannot vectorise Adam's loop), and each loop is
// compiled for several x86 levels and
// picked at load time (the baseline build has only SSE2).
#include <cstdint>

namespace erlvlm::rl::kernels {

// rows x out row-major y: y += bias per row, then max(y, 0) when relu.
void add_bias_rows(float* y, const float* bias, int64_t rows, int64_t out, bool relu);

// ReLU's backward: grad[i] = 0 where output[i] <= 0.
void relu_mask(float* grad, const float* output, int64_t n);

// One input vector through a linear layer: y = W x + b, W [out, in]
// row-major as torch::nn::Linear stores it. Sixteen partial sums per dot product, so the
// compiler vectorises it without reassociating (the policy's batch-1 forward at each step).
void linear_vector(float* y, const float* weight, const float* bias, const float* x, int64_t out, int64_t in);

struct AdamScalars {
  float beta1, one_minus_beta1, beta2, one_minus_beta2, sqrt_correction2, eps, step_size;
};

// torch::optim::Adam's update of n parameters w with gradient g and moments m, v.
void adam(float* w, float* m, float* v, const float* g, int64_t n, const AdamScalars& a);

}  // namespace erlvlm::rl::kernels
