#include "erlvlm/compute/cpu_memory.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace erlvlm::compute {
namespace {

TEST(CpuBlockCache, AFreedLargeBlockServesTheNextTensorOfItsSize) {
  cache_large_cpu_blocks();  // process-wide from here on (idempotent)
  const auto before = cpu_block_cache_stats();
  void* first = nullptr;
  {
    auto big = torch::ones({4 << 20}, torch::kFloat32);  // 16 MiB
    first = big.data_ptr();
  }
  EXPECT_GE(cpu_block_cache_stats().cached_bytes, std::size_t{16} << 20);
  auto again = torch::empty({4 << 20}, torch::kFloat32);
  EXPECT_EQ(again.data_ptr(), first);
  auto after = cpu_block_cache_stats();
  EXPECT_EQ(after.reused, before.reused + 1);
  // A much smaller request (under 8/9 of the block) does not take the block: it would waste it.
  auto small = torch::empty({2 << 20}, torch::kFloat32);
  EXPECT_NE(small.data_ptr(), first);
  // Tensors from the cache are ordinary: arithmetic, resize, and freeing work.
  again.fill_(2);
  EXPECT_DOUBLE_EQ(again.sum().item<double>(), 2.0 * (4 << 20));
  again.resize_({8 << 20});
  again.fill_(1);
  EXPECT_DOUBLE_EQ(again.sum().item<double>(), 8 << 20);
}

TEST(CpuBlockCache, SmallTensorsBypassIt) {
  cache_large_cpu_blocks();
  const auto before = cpu_block_cache_stats();
  for (int i = 0; i < 100; ++i) auto t = torch::rand({1000});
  const auto after = cpu_block_cache_stats();
  EXPECT_EQ(after.fresh, before.fresh);
  EXPECT_EQ(after.reused, before.reused);
}

}  // namespace
}  // namespace erlvlm::compute
