// IQL: the expectile loss, advantage weighting that picks the data's better actions where
// behaviour cloning averages them, the discrete gripper head and its class weights, and a
// checkpoint round trip.
#include "erlvlm/rl/iql.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <sstream>

namespace erlvlm::rl {
namespace {

// Saves `from` to bytes and loads them into `to`, as a checkpoint does.
template <typename Agent>
void copy_through_archive(const Agent& from, Agent& to) {
  std::stringstream bytes;
  torch::serialize::OutputArchive out;
  from.save(out);
  out.save_to(bytes);
  torch::serialize::InputArchive in;
  in.load_from(bytes);
  to.load(in);
}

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

TEST(Iql, InverseFrequencyWeightsBalanceTheClasses) {
  const auto w = inverse_frequency_weights(torch::tensor({0, 0, 0, 1}), 2);
  EXPECT_DOUBLE_EQ(w[0], 4.0 / 6.0);
  EXPECT_DOUBLE_EQ(w[1], 2.0);
  const auto absent = inverse_frequency_weights(torch::tensor({0, 2, 2, 2}), 3);
  EXPECT_DOUBLE_EQ(absent[0], 4.0 / 3.0);
  EXPECT_DOUBLE_EQ(absent[1], 0.0);
  EXPECT_DOUBLE_EQ(absent[2], 4.0 / 9.0);
  EXPECT_TRUE(torch::equal(gripper_labels(torch::tensor({{0.3f, -0.2f}, {-0.5f, 0.7f}, {0.1f, 0.0f}})),
                           torch::tensor({0, 1, 0})));
}

// The gripper closes in one state of ten (obs[0] > 1.28); the arm's dimension is noise.
ReplayBuffer gripper_data() {
  ReplayBuffer buffer(4096, 3, 2);
  std::mt19937_64 rng(2);
  std::normal_distribution<float> normal;
  for (int i = 0; i < 4096; ++i) {
    const float obs[3] = {normal(rng), normal(rng), normal(rng)};
    const float action[2] = {0.3f * normal(rng), obs[0] > 1.28f ? 1.0f : -1.0f};
    buffer.add(obs, action, 0.0f, obs, true, true);
  }
  return buffer;
}

// Share of the closing states in which the deterministic policy closes, and of the others in
// which it opens; the gripper action is always exactly -1 or +1.
std::pair<double, double> gripper_recall(IqlAgent& agent) {
  std::mt19937_64 rng(11);
  std::normal_distribution<float> normal;
  int close = 0, closed = 0, open = 0, opened = 0;
  for (int i = 0; i < 2000; ++i) {
    const float obs[3] = {normal(rng), normal(rng), normal(rng)};
    float action[2];
    agent.act(obs, action, false);
    EXPECT_TRUE(action[1] == 1.0f || action[1] == -1.0f);
    if (obs[0] > 1.28f) close++, closed += action[1] > 0;
    else open++, opened += action[1] < 0;
  }
  return {static_cast<double>(closed) / close, static_cast<double>(opened) / open};
}

TEST(Iql, TheDiscreteGripperWithInverseFrequencyWeightsLearnsTheRareClass) {
  torch::set_num_threads(1);
  ReplayBuffer data = gripper_data();
  IqlSettings s;
  s.hidden = 32;
  s.batch_size = 128;
  s.lr = 1e-3;
  s.discrete_gripper = true;
  IqlSettings weighted = s;
  weighted.gripper_class_weights = inverse_frequency_weights(gripper_labels(data.all_actions().slice(0, 0, data.size())), 2);
  EXPECT_GT(weighted.gripper_class_weights[1], 4.0);  // about 1 / (2 * 0.1)
  IqlAgent plain(3, 2, s, 5), balanced(3, 2, weighted, 5);
  for (int i = 0; i < 150; ++i) {
    plain.behaviour_cloning_update(data.sample(s.batch_size, plain.rng()));
    balanced.behaviour_cloning_update(data.sample(s.batch_size, balanced.rng()));
  }
  const auto [plain_close, plain_open] = gripper_recall(plain);
  const auto [balanced_close, balanced_open] = gripper_recall(balanced);
  std::printf("closing-state recall: unweighted %.3f, weighted %.3f; opening: %.3f, %.3f\n", plain_close,
              balanced_close, plain_open, balanced_open);
  EXPECT_GT(balanced_close, 0.8);
  EXPECT_GT(balanced_open, 0.8);
  EXPECT_GT(balanced_close, plain_close + 0.2);
  EXPECT_THROW(IqlAgent(3, 1, s, 1), std::invalid_argument);  // no arm dimension left
}

TEST(Iql, ACheckpointRestoresTheSameAgent) {
  for (const bool gripper : {false, true}) {
  SCOPED_TRACE(gripper ? "discrete gripper" : "Gaussian only");
  ReplayBuffer data = bandit_data();
  IqlSettings s;
  s.hidden = 32;
  s.discrete_gripper = gripper;
  IqlAgent agent(3, 2, s, 4);
  for (int i = 0; i < 20; ++i) agent.update(data);
  IqlAgent restored(3, 2, s, 99);
  copy_through_archive(agent, restored);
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
}

// Two contexts, three actions tried uniformly; reward 1 for action 2 in context 0 and for
// action 0 in context 1. IQL's policy takes the rewarded action; behaviour cloning stays near
// the data's uniform choice.
ReplayBuffer contextual_bandit() {
  ReplayBuffer buffer(3000, 2, 1);
  for (int i = 0; i < 3000; ++i) {
    const int context = i % 2, action = (i / 2) % 3;
    const float obs[2] = {context == 0 ? 1.0f : 0.0f, context == 1 ? 1.0f : 0.0f};
    const float a = static_cast<float>(action);
    const bool good = (context == 0 && action == 2) || (context == 1 && action == 0);
    buffer.add(obs, &a, good ? 1.0f : 0.0f, obs, true, true);
  }
  return buffer;
}

TEST(DiscreteIql, PicksEachContextsRewardedActionWhereBehaviourCloningStaysUniform) {
  torch::set_num_threads(1);
  ReplayBuffer data = contextual_bandit();
  IqlSettings s;
  s.hidden = 32;
  s.batch_size = 128;
  s.lr = 1e-3;
  s.expectile = 0.5;  // ALFRED's
  s.beta = 5;
  DiscreteIqlAgent iql(2, 3, s, 3), cloning(2, 3, s, 3);
  for (int i = 0; i < 400; ++i)
    iql.update(data), cloning.behaviour_cloning_update(data.sample(s.batch_size, cloning.rng()));
  const float c0[2] = {1, 0}, c1[2] = {0, 1};
  EXPECT_EQ(iql.act(c0, false), 2);
  EXPECT_EQ(iql.act(c1, false), 0);
  const auto p = iql.action_probs(torch::tensor({{1.0f, 0.0f}, {0.0f, 1.0f}}));
  EXPECT_GT(p[0][2].item<double>(), 0.6);
  EXPECT_GT(p[1][0].item<double>(), 0.6);
  const auto b = cloning.action_probs(torch::tensor({{1.0f, 0.0f}}));
  EXPECT_LT(b.max().item<double>(), 0.45);
  // tau = 0.5: V is the data's mean return per context (1/3), Q of the rewarded action near 1.
  EXPECT_NEAR(iql.value(torch::tensor({{1.0f, 0.0f}})).item<double>(), 1.0 / 3.0, 0.15);
  EXPECT_GT(iql.q_values(torch::tensor({{1.0f, 0.0f}}))[0][2].item<double>(), 0.7);
  // Sampling follows the policy's probabilities.
  int taken = 0;
  for (int i = 0; i < 200; ++i) taken += iql.act(c0, true) == 2;
  EXPECT_GT(taken, 100);
  EXPECT_THROW(DiscreteIqlAgent(2, 1, s, 1), std::invalid_argument);
}

TEST(DiscreteIql, ActionWeightsAndACheckpointRoundTrip) {
  torch::set_num_threads(1);
  // Behaviour cloning on data that takes action 1 one time in ten: weighted by inverse
  // frequency, the rare action's probability rises to the others' share.
  ReplayBuffer data(2000, 1, 1);
  for (int i = 0; i < 2000; ++i) {
    const float obs = 1.0f, a = i % 10 == 0 ? 1.0f : 0.0f;
    data.add(&obs, &a, 0.0f, &obs, true, true);
  }
  IqlSettings s;
  s.hidden = 16;
  s.lr = 1e-2;
  DiscreteIqlAgent plain(1, 2, s, 1), weighted(1, 2, s, 1);
  weighted.set_action_weights(inverse_frequency_weights(data.all_actions().slice(0, 0, data.size()), 2));
  for (int i = 0; i < 300; ++i) {
    plain.behaviour_cloning_update(data.sample(256, plain.rng()));
    weighted.behaviour_cloning_update(data.sample(256, weighted.rng()));
  }
  const auto one = torch::ones({1, 1});
  EXPECT_NEAR(plain.action_probs(one)[0][1].item<double>(), 0.1, 0.05);
  EXPECT_NEAR(weighted.action_probs(one)[0][1].item<double>(), 0.5, 0.1);
  EXPECT_THROW(weighted.set_action_weights({1.0}), std::invalid_argument);

  DiscreteIqlAgent restored(1, 2, s, 77);
  copy_through_archive(weighted, restored);
  EXPECT_TRUE(torch::equal(restored.action_probs(one), weighted.action_probs(one)));
  EXPECT_TRUE(torch::equal(restored.q_values(one), weighted.q_values(one)));
}

}  // namespace
}  // namespace erlvlm::rl
