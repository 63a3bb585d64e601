#include "erlvlm/rl/state_entropy.h"

#include <gtest/gtest.h>

#include "erlvlm/compute/cpu_memory.h"

namespace erlvlm::rl {
namespace {

TEST(StateEntropy, KnnDistanceMatchesBruteForce) {
  torch::manual_seed(2);
  auto ref = torch::randn({300, 5});
  auto q = torch::cat({ref.slice(0, 0, 10), torch::randn({6, 5})});
  auto fast = knn_distance(q, ref, 5, 64);  // several chunks
  auto d = torch::cdist(q, ref);
  auto brute = std::get<0>(d.kthvalue(6, 1));
  EXPECT_TRUE(torch::allclose(fast, brute, 1e-4, 1e-4));
}

TEST(StateEntropy, NovelStatesGetALargerIntrinsicReward) {
  torch::manual_seed(3);
  auto visited = torch::randn({1000, 3}) * 0.1;  // states near the origin
  auto q = torch::tensor({{0.0f, 0.0f, 0.0f}, {2.0f, 2.0f, 2.0f}});
  auto r = knn_distance(q, visited, 5);
  EXPECT_GT(r[1].item<float>(), 10 * r[0].item<float>());
}

TEST(StateEntropy, RunningStdMatchesTheWholeSample) {
  torch::manual_seed(4);
  auto x = torch::randn({4000}) * 3 + 1;
  RunningStd s;
  for (int i = 0; i < 8; ++i) s.update(x.slice(0, i * 500, (i + 1) * 500));
  EXPECT_NEAR(s.std(), x.std().item<double>(), 0.01);
  EXPECT_NEAR(s.mean, x.mean().item<double>(), 0.01);
}

// The k-NN keeps its memory as the stored states grow by one a step (the PEBBLE phase): libtorch's
// block cache, which the app installs, is asked for no fresh large block after the first call.
// Tensors sized by the states had made it ~200 here, and filled the cache with ~4 GB of
// outgrown blocks in a paper-preset run.
TEST(StateEntropy, KnnDistanceReusesItsMemoryAsTheStatesGrow) {
  compute::cache_large_cpu_blocks();  // process-wide from here on, as in the app
  torch::manual_seed(4);
  // From 7,000 states of 39 floats the states' squares too are a large block (over 1 MiB).
  auto states = torch::randn({7200, 39}), queries = torch::randn({512, 39});
  knn_distance(queries, states.narrow(0, 0, 7000), 5);
  const auto before = compute::cpu_block_cache_stats();
  for (int64_t n = 7001; n <= 7200; ++n) knn_distance(queries, states.narrow(0, 0, n), 5);
  EXPECT_LE(compute::cpu_block_cache_stats().fresh - before.fresh, 1u);
}

}  // namespace
}  // namespace erlvlm::rl
