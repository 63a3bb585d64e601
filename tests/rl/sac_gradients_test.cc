// The hand-derived SAC gradients and the fused Adam step against the autograd formulation
// (AutogradSacLosses, sac.gradients=autograd): the same losses, gradients and parameters to
// float rounding, with the same noise drawn from torch's generator.
#include "erlvlm/rl/sac_gradients.h"

#include "erlvlm/rl/sac_autograd.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace erlvlm::rl {
namespace {

// Within float rounding of autograd's summation order: relative to the tensor's largest entry.
void expect_close(const torch::Tensor& got, const torch::Tensor& want, const std::string& what) {
  ASSERT_EQ(got.sizes(), want.sizes()) << what;
  const double scale = want.abs().max().item<double>();
  const double diff = (got - want).abs().max().item<double>();
  EXPECT_LE(diff, 1e-5 * scale + 1e-9) << what << ": largest difference " << diff << " of " << scale;
}

struct Fixture {
  SacAgent agent{39, 4, SacSettings{}, 11};
  ReplayBuffer buffer{4096, 39, 4};
  std::mt19937_64 rng{3};

  Fixture() {
    torch::set_num_threads(2);
    std::normal_distribution<float> normal;
    std::vector<float> obs(39), next(39), action(4);
    for (int i = 0; i < 4096; ++i) {
      for (auto& x : obs) x = normal(rng);
      for (auto& x : next) x = normal(rng);
      for (auto& x : action) x = std::tanh(normal(rng));
      buffer.add(obs.data(), action.data(), normal(rng), next.data(), i % 500 == 499, false);
    }
    // Away from the initial weights, so every term of the gradients is exercised.
    for (int64_t step = 1; step <= 30; ++step) agent.update(buffer, step);
  }
};

TEST(SacGradients, CriticGradientsMatchAutograd) {
  Fixture f;
  const auto& batch = f.buffer.sample(512, f.rng);
  const double alpha = 0.37, discount = 0.99;
  at::Generator gen = at::detail::getDefaultCPUGenerator();
  const auto noise_state = gen.get_state();
  SacGradients gradients;
  const double loss = gradients.critic_loss(f.agent.actor(), f.agent.critic(), f.agent.critic_target(), batch,
                                            batch.reward, alpha, discount);

  gen.set_state(noise_state);
  AutogradSacLosses reference;
  const double reference_loss = reference.critic_loss(f.agent.actor(), f.agent.critic(), f.agent.critic_target(), batch,
                                                      batch.reward, alpha, discount);
  EXPECT_NEAR(loss, reference_loss, 1e-4 * std::abs(reference_loss));
  const auto params = f.agent.critic()->parameters();
  ASSERT_EQ(gradients.critic_grads().size(), params.size());
  ASSERT_EQ(reference.critic_grads().size(), params.size());
  for (size_t i = 0; i < params.size(); ++i)
    expect_close(gradients.critic_grads()[i], reference.critic_grads()[i], "critic parameter " + std::to_string(i));
}

TEST(SacGradients, ActorGradientsMatchAutogradAndLeaveTheCriticAlone) {
  Fixture f;
  const auto& batch = f.buffer.sample(512, f.rng);
  const double alpha = 0.37;
  at::Generator gen = at::detail::getDefaultCPUGenerator();
  const auto noise_state = gen.get_state();
  auto critic_before = f.agent.critic()->parameters()[0].clone();
  SacGradients gradients;
  const auto result = gradients.actor_loss(f.agent.actor(), f.agent.critic(), batch.obs, alpha);
  EXPECT_TRUE(torch::equal(critic_before, f.agent.critic()->parameters()[0]));

  gen.set_state(noise_state);
  AutogradSacLosses reference;
  const auto want = reference.actor_loss(f.agent.actor(), f.agent.critic(), batch.obs, alpha);
  EXPECT_TRUE(torch::equal(critic_before, f.agent.critic()->parameters()[0]));
  EXPECT_NEAR(result.loss, want.loss, 1e-4 * std::abs(want.loss) + 1e-6);
  EXPECT_NEAR(result.mean_log_prob, want.mean_log_prob, 1e-4 * std::abs(want.mean_log_prob));
  const auto params = f.agent.actor()->parameters();
  ASSERT_EQ(gradients.actor_grads().size(), params.size());
  for (size_t i = 0; i < params.size(); ++i)
    expect_close(gradients.actor_grads()[i], reference.actor_grads()[i], "actor parameter " + std::to_string(i));
}

// An agent built with sac.gradients=autograd learns what the derived one does: after a few
// updates from the same start and noise, their parameters differ by a tiny share of how far
// the updates moved them.
TEST(SacGradients, AnAutogradAgentLearnsAsTheDerivedOne) {
  Fixture f;
  std::vector<torch::Tensor> start, after[2];
  for (auto kind : {SacGradientsKind::Derived, SacGradientsKind::Autograd}) {
    SacSettings s;
    s.gradients = kind;
    SacAgent agent(39, 4, s, 7);  // seeds torch's generator too: the same noise
    auto all = [&] {
      std::vector<torch::Tensor> p;
      for (const auto& t : agent.actor()->parameters()) p.push_back(t.detach().clone());
      for (const auto& t : agent.critic()->parameters()) p.push_back(t.detach().clone());
      return p;
    };
    if (start.empty()) start = all();
    for (int64_t step = 1; step <= 8; ++step) agent.update(f.buffer, step);
    after[kind == SacGradientsKind::Autograd] = all();
  }
  double moved = 0, apart = 0;
  for (size_t i = 0; i < start.size(); ++i) {
    moved += (after[0][i] - start[i]).pow(2).sum().item<double>();
    apart += (after[1][i] - after[0][i]).pow(2).sum().item<double>();
  }
  EXPECT_GT(moved, 0);
  EXPECT_LT(std::sqrt(apart), 1e-3 * std::sqrt(moved));
}

// The update is split into a fixed number of tasks, whatever the thread count, so an agent
// trained on one thread and one trained on two hold the same parameters bit for bit.
TEST(SacGradients, UpdatesGiveTheSameNumbersOnOneThreadOrTwo) {
  Fixture f;
  std::vector<std::vector<torch::Tensor>> params;
  for (int threads : {1, 2}) {
    torch::set_num_threads(threads);
    SacAgent agent(39, 4, SacSettings{}, 7);  // seeds torch's generator too: the same noise
    for (int64_t step = 1; step <= 6; ++step) agent.update(f.buffer, step);
    std::vector<torch::Tensor> p;
    for (const auto& t : agent.actor()->parameters()) p.push_back(t.detach().clone());
    for (const auto& t : agent.critic()->parameters()) p.push_back(t.detach().clone());
    for (const auto& t : agent.critic_target()->parameters()) p.push_back(t.detach().clone());
    params.push_back(p);
  }
  torch::set_num_threads(2);
  ASSERT_EQ(params[0].size(), params[1].size());
  for (size_t i = 0; i < params[0].size(); ++i)
    EXPECT_TRUE(torch::equal(params[0][i], params[1][i])) << "parameter " << i << " differs";
}

// Three steps on random gradients give torch::optim::Adam's parameters; its state, saved
// after fused steps, loads into torch's Adam, which then continues alike.
TEST(SacGradients, AdamStepIsTorchAdamAndSharesItsState) {
  torch::manual_seed(5);
  auto fused_param = torch::randn({64, 33}), torch_param = fused_param.clone().requires_grad_(true);
  fused_param.requires_grad_(true);
  auto options = torch::optim::AdamOptions(3e-4).betas(std::make_tuple(0.9, 0.999));
  torch::optim::Adam fused({fused_param}, options), reference({torch_param}, options);
  for (int step = 0; step < 3; ++step) {
    auto grad = torch::randn({64, 33}) * (step + 1);
    torch_param.mutable_grad() = grad.clone();
    reference.step();
    adam_step(fused, {grad});
    EXPECT_LE((fused_param - torch_param).abs().max().item<double>(), 1e-6);  // a step is 3e-4
  }

  std::stringstream saved;
  {
    torch::serialize::OutputArchive archive;
    fused.save(archive);
    archive.save_to(saved);
  }
  auto restored_param = fused_param.detach().clone().requires_grad_(true);
  torch::optim::Adam restored({restored_param}, options);
  torch::serialize::InputArchive archive;
  archive.load_from(saved);
  restored.load(archive);
  auto grad = torch::randn({64, 33});
  restored_param.mutable_grad() = grad.clone();
  restored.step();
  adam_step(fused, {grad});
  EXPECT_LE((fused_param - restored_param).abs().max().item<double>(), 1e-6);
}

TEST(SacGradients, AdamStepRefusesMismatchedGradients) {
  auto p = torch::zeros({4, 4}).requires_grad_(true);
  torch::optim::Adam optimizer({p}, torch::optim::AdamOptions(1e-3));
  EXPECT_THROW(adam_step(optimizer, {}), std::exception);
  EXPECT_THROW(adam_step(optimizer, {torch::zeros({4, 5})}), std::exception);
  torch::optim::Adam decaying({p}, torch::optim::AdamOptions(1e-3).weight_decay(0.1));
  EXPECT_THROW(adam_step(decaying, {torch::zeros({4, 4})}), std::exception);
}

}  // namespace
}  // namespace erlvlm::rl
