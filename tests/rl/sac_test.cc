#include "erlvlm/rl/sac.h"

#include <gtest/gtest.h>

#include <cmath>

namespace erlvlm::rl {
namespace {

// A point on a line must move to a goal: obs (x, goal), action a in [-1,1], x += 0.1 a,
// reward -|x - goal|, 30 steps an episode. A random policy scores about -14; moving straight
// to the goal about -4.
struct Reach {
  float x = 0, goal = 0;
  int t = 0;
  std::mt19937_64 rng;
  explicit Reach(uint64_t seed) : rng(seed) {}
  void reset(float* obs) {
    std::uniform_real_distribution<float> u(-0.8f, 0.8f);
    x = u(rng), goal = u(rng), t = 0;
    obs[0] = x, obs[1] = goal;
  }
  float step(const float* a, float* obs, bool* done) {
    x = std::clamp(x + 0.1f * a[0], -1.f, 1.f);
    ++t;
    *done = t >= 30;
    obs[0] = x, obs[1] = goal;
    return -std::abs(x - goal);
  }
};

double evaluate(SacAgent& agent, int episodes) {
  Reach env(1234);
  double total = 0;
  for (int e = 0; e < episodes; ++e) {
    float obs[2], a[1];
    bool done = false;
    env.reset(obs);
    while (!done) {
      agent.act(obs, a, false);
      total += env.step(a, obs, &done);
    }
  }
  return total / episodes;
}

TEST(Sac, LearnsASmallControlProblem) {
  torch::set_num_threads(1);
  SacSettings s;
  s.hidden = 64;
  s.hidden_layers = 2;
  s.batch_size = 128;
  s.lr = 1e-3;
  SacAgent agent(2, 1, s, 7);
  ReplayBuffer buffer(20000, 2, 1);
  Reach env(1);
  float obs[2], next[2], a[1];
  env.reset(obs);
  const double before = evaluate(agent, 10);
  for (int64_t step = 0; step < 4000; ++step) {
    if (step < 500) {
      std::uniform_real_distribution<float> u(-1, 1);
      a[0] = u(agent.rng());
    } else {
      agent.act(obs, a, true);
    }
    bool done;
    float r = env.step(a, next, &done);
    buffer.add(obs, a, r, next, done, false);  // time limit: keep bootstrapping
    std::copy(next, next + 2, obs);
    if (done) env.reset(obs);
    if (step >= 500) agent.update(buffer, step);
  }
  const double after = evaluate(agent, 10);
  EXPECT_GT(after, -6.0) << "return before training: " << before;
  EXPECT_GT(after, before + 3.0);
}

TEST(Sac, StateEntropyUpdateRunsAndResetCriticKeepsTheActor) {
  SacSettings s;
  s.hidden = 32;
  s.batch_size = 32;
  SacAgent agent(3, 2, s, 1);
  ReplayBuffer buffer(500, 3, 2);
  float o[3] = {0, 0, 0}, a[2] = {0, 0};
  for (int i = 0; i < 100; ++i) {
    o[0] = static_cast<float>(i) / 100;
    buffer.add(o, a, 0.f, o, false, false);
  }
  auto stats = agent.update_state_entropy(buffer, 1);
  EXPECT_GT(stats.batch_reward, 0);  // normalised k-NN distances are positive
  float before[2], after[2];
  agent.act(o, before, false);
  agent.reset_critic();
  agent.act(o, after, false);
  EXPECT_EQ(before[0], after[0]);
}

// act() computes the policy in its own loops: it must give the actor's function, the mean when
// evaluating and tanh(mu + noise * std) with the agent's own noise stream when exploring.
TEST(Sac, ActionsAreTheActorsPolicy) {
  SacSettings s;  // the paper's 3 x 256
  SacAgent agent(39, 4, s, 11);
  torch::manual_seed(5);
  auto obs = torch::randn({1, 39}) * 3;
  const auto [mu, log_std] = agent.actor()->forward(obs);
  float a[4];
  agent.act(obs.data_ptr<float>(), a, false);
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(a[i], std::tanh(mu[0][i].item<float>()), 2e-6) << i;

  std::mt19937_64 noise_rng = agent.rng();
  std::normal_distribution<float> normal;
  agent.act(obs.data_ptr<float>(), a, true);
  for (int i = 0; i < 4; ++i) {
    const float u = mu[0][i].item<float>() + normal(noise_rng) * std::exp(log_std[0][i].item<float>());
    EXPECT_NEAR(a[i], std::tanh(u), 2e-5) << i;
  }
  EXPECT_EQ(noise_rng, agent.rng());  // one draw per action dimension, no more
}

TEST(Sac, CheckpointRoundTripGivesTheSamePolicy) {
  SacSettings s;
  s.hidden = 16;
  SacAgent agent(2, 1, s, 3), other(2, 1, s, 4);
  torch::serialize::OutputArchive out;
  agent.save(out);
  std::stringstream ss;
  out.save_to(ss);
  torch::serialize::InputArchive in;
  in.load_from(ss);
  other.load(in);
  float obs[2] = {0.3f, -0.2f}, a1[1], a2[1];
  agent.act(obs, a1, false);
  other.act(obs, a2, false);
  EXPECT_EQ(a1[0], a2[0]);
  EXPECT_NEAR(other.alpha(), 0.1, 1e-6);
}

}  // namespace
}  // namespace erlvlm::rl
