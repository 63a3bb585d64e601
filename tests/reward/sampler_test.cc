#include "erlvlm/reward/sampler.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <set>

namespace erlvlm::reward {
namespace {

std::vector<int64_t> composition(const std::vector<int64_t>& batch, const std::vector<int64_t>& labels, int n) {
  std::vector<int64_t> c(n, 0);
  for (auto i : batch) ++c[labels[i]];
  return c;
}

void expect_partition(const Batches& batches, int64_t n, int64_t batch_size) {
  std::vector<int> seen(n, 0);
  for (const auto& b : batches) {
    EXPECT_LE(static_cast<int64_t>(b.size()), batch_size);
    for (auto i : b) ++seen[i];
  }
  for (int64_t i = 0; i < n; ++i) EXPECT_EQ(seen[i], 1) << "index " << i;
}

TEST(StratifiedBatches, ImbalancedDatasetSpreadsRareClasses) {
  std::vector<int64_t> labels;
  for (int i = 0; i < 90; ++i) labels.push_back(0);
  for (int i = 0; i < 9; ++i) labels.push_back(1);
  labels.push_back(2);
  std::mt19937_64 rng(3);
  auto batches = stratified_batches(labels, 3, 25, rng);
  ASSERT_EQ(batches.size(), 4u);
  expect_partition(batches, 100, 25);
  // 4 batches: floor(count/4) = (22, 2, 0) each, remainders (2, 1, 1) handed out minority
  // first, one per batch, then the majority class tops up.
  EXPECT_EQ(composition(batches[0], labels, 3), (std::vector<int64_t>{22, 2, 1}));
  EXPECT_EQ(composition(batches[1], labels, 3), (std::vector<int64_t>{22, 3, 0}));
  EXPECT_EQ(composition(batches[2], labels, 3), (std::vector<int64_t>{23, 2, 0}));
  EXPECT_EQ(composition(batches[3], labels, 3), (std::vector<int64_t>{23, 2, 0}));
}

TEST(StratifiedBatches, BalancedClassesGiveBalancedBatches) {
  std::vector<int64_t> labels(100);
  for (int i = 0; i < 100; ++i) labels[i] = i % 2;
  std::mt19937_64 rng(1);
  auto batches = stratified_batches(labels, 2, 20, rng);
  ASSERT_EQ(batches.size(), 5u);
  for (const auto& b : batches) EXPECT_EQ(composition(b, labels, 2), (std::vector<int64_t>{10, 10}));
}

TEST(StratifiedBatches, EveryBatchHoldsEveryClassWithEnoughSamples) {
  std::vector<int64_t> labels;
  for (int i = 0; i < 1000; ++i) labels.push_back(i < 800 ? 0 : i < 950 ? 1 : 2);
  std::mt19937_64 rng(9);
  auto batches = stratified_batches(labels, 3, 64, rng);
  expect_partition(batches, 1000, 64);
  for (size_t b = 0; b < batches.size(); ++b) {
    auto c = composition(batches[b], labels, 3);
    EXPECT_GT(c[0], 0);
    EXPECT_GT(c[1], 0) << "batch " << b;
    EXPECT_GT(c[2], 0) << "batch " << b;
  }
}

TEST(StratifiedBatches, OrderDependsOnTheSeed) {
  std::vector<int64_t> labels(50, 0);
  for (int i = 0; i < 10; ++i) labels[i] = 1;
  std::mt19937_64 a(1), b(2);
  EXPECT_NE(stratified_batches(labels, 2, 16, a), stratified_batches(labels, 2, 16, b));
}

TEST(UniformBatches, PartitionTheDataset) {
  std::mt19937_64 rng(1);
  auto batches = uniform_batches(103, 10, rng);
  EXPECT_EQ(batches.size(), 11u);
  EXPECT_EQ(batches.back().size(), 3u);
  expect_partition(batches, 103, 10);
}

}  // namespace
}  // namespace erlvlm::reward
