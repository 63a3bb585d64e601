#include "erlvlm/rl/state_entropy.h"

#include <gtest/gtest.h>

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

}  // namespace
}  // namespace erlvlm::rl
