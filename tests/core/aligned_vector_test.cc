#include "erlvlm/core/aligned_vector.h"

#include <gtest/gtest.h>

#include <cstdint>

namespace erlvlm {
namespace {

bool on_cache_line(const void* p) { return reinterpret_cast<std::uintptr_t>(p) % 64 == 0; }

// The kernels load whole 64-byte vectors from these buffers: their data must start on a line
// whatever the size, and again after the vector grows into a new block.
TEST(CacheAlignedVector, DataStartsOnACacheLineAtEverySizeAndAfterGrowing) {
  for (size_t n : {1, 3, 16, 17, 1000, 70000, 300000}) {
    CacheAlignedVector<float> floats(n, 1.5f);
    CacheAlignedVector<std::uint16_t> halves(n);
    EXPECT_TRUE(on_cache_line(floats.data())) << n;
    EXPECT_TRUE(on_cache_line(halves.data())) << n;
    floats.resize(3 * n + 5, 2.0f);
    EXPECT_TRUE(on_cache_line(floats.data())) << n;
    EXPECT_EQ(floats.front(), 1.5f);
    EXPECT_EQ(floats.back(), 2.0f);
  }
  // Interleaved with ordinary allocations, which glibc aligns to 16 bytes only.
  std::vector<CacheAlignedVector<float>> many;
  for (int i = 0; i < 64; ++i) {
    std::vector<char> filler(static_cast<size_t>(i) * 8 + 8);
    many.emplace_back(static_cast<size_t>(i) + 1);
    EXPECT_TRUE(on_cache_line(many.back().data())) << i;
  }
}

}  // namespace
}  // namespace erlvlm
