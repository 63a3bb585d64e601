// SAC's Adam on the compute threads never keeps subnormal moments (core/system.h says why).
#include <ATen/Parallel.h>
#include <gtest/gtest.h>

#include <vector>

#include "erlvlm/compute/threads.h"
#include "vector_kernels.h"

using erlvlm::rl::kernels::AdamScalars;

// A parameter whose gradient stays 0 (a dead ReLU unit's): its first moment shrinks by beta1
// a step. Without the flush it stops at 4 x 1.4e-45, a subnormal, after ~900 steps, and every
// later step pays the CPU's assist for it.
TEST(Subnormals, AdamMomentOfAZeroGradientReachesZeroOnEveryComputeThread) {
  erlvlm::compute::set_compute_threads(2);
  std::vector<float> moments(2, -1.0f);
  at::parallel_for(0, 2, 1, [&](int64_t lo, int64_t hi) {
    for (int64_t t = lo; t < hi; ++t) {
      float w = 0.5f, m = 1e-3f, v = 1e-6f;
      const float g = 0.0f;
      const AdamScalars a{0.9f, 0.1f, 0.999f, 0.001f, 1.0f, 1e-8f, 3e-4f};
      for (int i = 0; i < 2000; ++i) erlvlm::rl::kernels::adam(&w, &m, &v, &g, 1, a);
      moments[t] = m;
    }
  });
  EXPECT_EQ(moments[0], 0.0f);
  EXPECT_EQ(moments[1], 0.0f);
}
