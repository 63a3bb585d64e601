#include "erlvlm/core/system.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <thread>

namespace {

// The smallest normal float, halved: a subnormal unless the thread flushes it to zero.
float half_of_smallest_normal(float scale) { return std::numeric_limits<float>::min() * scale; }

}  // namespace

TEST(FlushSubnormals, ResultsBelowTheNormalRangeBecomeZeroHereAndInLaterThreads) {
  erlvlm::flush_subnormals_to_zero();
  volatile float half = 0.5f;  // volatile: computed at run time, under the thread's mode
  EXPECT_EQ(half_of_smallest_normal(half), 0.0f);
  float in_thread = -1.0f;
  std::thread([&] { in_thread = half_of_smallest_normal(half); }).join();
  EXPECT_EQ(in_thread, 0.0f);
  // Normal values are untouched.
  volatile float two = 2.0f;
  EXPECT_EQ(half_of_smallest_normal(two), 2.0f * std::numeric_limits<float>::min());
}
