// IQL: the expectile loss, advantage weighting that picks the data's better actions where
// behaviour cloning averages them, and a checkpoint round trip.
#include "erlvlm/rl/iql.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <sstream>

namespace erlvlm::rl {
namespace {

// The constant minimising the expectile loss over samples {0, 1} solves
// tau (1 - e) = (1 - tau) e, so e = tau: 0.5 is the mean, larger tau leans to the top.
TEST(Iql, ExpectileLossIsMinimisedAtTheExpectile) {
  const auto samples = torch::tensor({0.0f, 1.0f});
  for (double tau : {0.5, 0.7, 0.9}) {
    double best = 0, best_loss = INFINITY;
    for (int i = 0; i <= 1000; ++i) {
      const double e = i / 1000.0;
      const double loss = expectile_loss(samples - static_cast<float>(e), tau).item<double>();
      if (loss < best_loss) best_loss = loss, best = e;
    }
    EXPECT_NEAR(best, tau, 2e-3) << "tau " << tau;
  }
}

// One-step episodes of a 2-d bandit: half the data acts +0.8 (reward 1), half -0.8 (reward 0).
// Behaviour cloning (beta = 0: every weight 1) learns their mean, near 0; IQL's advantage
// weights pick +0.8.
ReplayBuffer bandit_data() {
  ReplayBuffer buffer(2048, 3, 2);
  std::mt19937_64 rng(1);
  std::normal_distribution<float> normal;
  for (int i = 0; i < 2048; ++i) {
    const float obs[3] = {normal(rng), normal(rng), normal(rng)};
    const bool good = i % 2 == 0;
    const float a = good ? 0.8f : -0.8f;
    const float action[2] = {a + 0.05f * normal(rng), a + 0.05f * normal(rng)};
    buffer.add(obs, action, good ? 1.0f : 0.0f, obs, true, true);
  }
  return buffer;
}

double mean_action(IqlAgent& agent) {
  std::mt19937_64 rng(9);
  std::normal_distribution<float> normal;
  double sum = 0;
  for (int i = 0; i < 50; ++i) {
    const float obs[3] = {normal(rng), normal(rng), normal(rng)};
    float action[2];
    agent.act(obs, action, false);
    sum += action[0] + action[1];
  }
  return sum / 100;
}

TEST(Iql, AdvantageWeightsPickTheBetterActionsBehaviourCloningAverages) {
  torch::set_num_threads(1);  // small nets: a second thread only spins
  ReplayBuffer data = bandit_data();
  IqlSettings s;
  s.hidden = 64;
  s.batch_size = 128;
  s.lr = 1e-3;
  s.expectile = 0.7;
  s.beta = 3;
  IqlAgent iql(3, 2, s, 4), cloning(3, 2, s, 4);
  for (int i = 0; i < 400; ++i)
    iql.update(data), cloning.behaviour_cloning_update(data.sample(s.batch_size, cloning.rng()));
  EXPECT_GT(mean_action(iql), 0.5);
  EXPECT_LT(std::abs(mean_action(cloning)), 0.3);
  // V sits between the two returns, above their mean for tau > 0.5.
  const double v = iql.value(torch::zeros({1, 3})).item<double>();
  EXPECT_GT(v, 0.5);
  EXPECT_LT(v, 1.0);
}

TEST(Iql, ACheckpointRestoresTheSameAgent) {
  ReplayBuffer data = bandit_data();
  IqlSettings s;
  s.hidden = 32;
  IqlAgent agent(3, 2, s, 4);
  for (int i = 0; i < 20; ++i) agent.update(data);
  std::stringstream bytes;
  {
    torch::serialize::OutputArchive out;
    agent.save(out);
    out.save_to(bytes);
  }
  IqlAgent restored(3, 2, s, 99);
  torch::serialize::InputArchive in;
  in.load_from(bytes);
  restored.load(in);
  const float obs[3] = {0.3f, -1.0f, 0.5f};
  float a[2], b[2];
  agent.act(obs, a, false);
  restored.act(obs, b, false);
  EXPECT_EQ(a[0], b[0]);
  EXPECT_EQ(a[1], b[1]);
  const auto batch = data.sample(64, agent.rng());
  // The same update from the same state (optimisers included) gives the same losses.
  torch::manual_seed(3);
  const IqlStats x = agent.update_on(batch);
  torch::manual_seed(3);
  const IqlStats y = restored.update_on(batch);
  EXPECT_DOUBLE_EQ(x.critic_loss, y.critic_loss);
  EXPECT_DOUBLE_EQ(x.actor_loss, y.actor_loss);
}

}  // namespace
}  // namespace erlvlm::rl
