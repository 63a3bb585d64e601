#include "erlvlm/rl/iql.h"

#include <algorithm>
#include <cmath>

namespace erlvlm::rl {

torch::Tensor expectile_loss(const torch::Tensor& u, double tau) {
  const auto weight = torch::where(u < 0, torch::full_like(u, 1.0 - tau), torch::full_like(u, tau));
  return (weight * u.pow(2)).mean();
}

namespace {
torch::nn::Sequential value_net(int64_t in, int64_t hidden, int64_t layers) {
  torch::nn::Sequential net;
  for (int64_t l = 0; l < layers; ++l) {
    net->push_back(torch::nn::Linear(l == 0 ? in : hidden, hidden));
    net->push_back(torch::nn::ReLU());
  }
  net->push_back(torch::nn::Linear(layers == 0 ? in : hidden, 1));
  return net;
}

std::unique_ptr<torch::optim::Adam> adam(const std::vector<torch::Tensor>& params, double lr) {
  return std::make_unique<torch::optim::Adam>(params, torch::optim::AdamOptions(lr));
}

void step(torch::optim::Adam& optimizer, const torch::Tensor& loss) {
  optimizer.zero_grad();
  loss.backward();
  optimizer.step();
}
}  // namespace

IqlAgent::IqlAgent(int64_t obs_dim, int64_t action_dim, const IqlSettings& s, uint64_t seed)
    : obs_dim_(obs_dim), action_dim_(action_dim), settings_(s), rng_(seed) {
  torch::manual_seed(seed);
  actor_ = Actor(obs_dim, action_dim, s.hidden, s.hidden_layers, s.log_std_min, s.log_std_max);
  critic_ = TwinCritic(obs_dim, action_dim, s.hidden, s.hidden_layers);
  critic_target_ = TwinCritic(obs_dim, action_dim, s.hidden, s.hidden_layers);
  copy_params(critic_target_, critic_);
  for (auto& p : critic_target_->parameters()) p.set_requires_grad(false);
  value_ = value_net(obs_dim, s.hidden, s.hidden_layers);
  actor_opt_ = adam(actor_->parameters(), s.lr);
  critic_opt_ = adam(critic_->parameters(), s.lr);
  value_opt_ = adam(value_->parameters(), s.lr);
}

torch::Tensor IqlAgent::value(const torch::Tensor& obs) { return value_->forward(obs); }

torch::Tensor IqlAgent::log_prob(const torch::Tensor& obs, const torch::Tensor& action) {
  auto [mu, log_std] = actor_->forward(obs);
  const double edge = 1.0 - 1e-6;
  auto a = action.clamp(-edge, edge);
  auto pre_tanh = torch::atanh(a);
  auto z = (pre_tanh - mu) * torch::exp(-log_std);
  auto gaussian = -0.5 * z.pow(2) - log_std - 0.5 * std::log(2 * M_PI);
  // log |d tanh / d pre| = log(1 - a^2).
  return (gaussian - torch::log1p(-a.pow(2) + 1e-12)).sum(-1, true);
}

void IqlAgent::act(const float* obs, float* action, bool sample) {
  torch::NoGradGuard no_grad;
  auto o = torch::from_blob(const_cast<float*>(obs), {1, obs_dim_}, torch::kFloat32);
  auto [mu, log_std] = actor_->forward(o);
  auto pre = mu[0].contiguous();
  const float* m = pre.data_ptr<float>();
  auto ls = log_std[0].contiguous();
  const float* s = ls.data_ptr<float>();
  std::normal_distribution<float> normal;
  for (int64_t i = 0; i < action_dim_; ++i) {
    const float u = sample ? m[i] + normal(rng_) * std::exp(s[i]) : m[i];
    action[i] = std::clamp(std::tanh(u), -1.0f, 1.0f);
  }
}

IqlStats IqlAgent::update(ReplayBuffer& buffer) { return update_on(buffer.sample(settings_.batch_size, rng_)); }

IqlStats IqlAgent::update_on(const TransitionBatch& b) {
  IqlStats stats;
  torch::Tensor target_q;
  {
    torch::NoGradGuard no_grad;
    auto tq = critic_target_->forward(b.obs, b.action);
    target_q = torch::min(tq[0], tq[1]);  // [B, 1]
  }
  // V: the expectile of the data's Q values.
  auto v = value_->forward(b.obs);
  auto value_loss = expectile_loss(target_q - v, settings_.expectile);
  step(*value_opt_, value_loss);

  // Q: one-step targets through V(s'), never through an action the data lacks.
  torch::Tensor y;
  {
    torch::NoGradGuard no_grad;
    y = b.reward + settings_.discount * b.not_done_no_max * value_->forward(b.next_obs);
  }
  auto q = critic_->forward(b.obs, b.action);
  auto critic_loss = (q - y.unsqueeze(0)).pow(2).mean({1, 2}).sum();
  step(*critic_opt_, critic_loss);
  soft_update(critic_target_, critic_, settings_.target_tau);

  // pi: advantage-weighted regression on the data's actions.
  torch::Tensor weight, advantage;
  {
    torch::NoGradGuard no_grad;
    advantage = target_q - value_->forward(b.obs);
    weight = torch::exp(settings_.beta * advantage).clamp_max(settings_.max_weight);
  }
  auto actor_loss = -(weight * log_prob(b.obs, b.action)).mean();
  step(*actor_opt_, actor_loss);

  stats.value_loss = value_loss.item<double>();
  stats.critic_loss = critic_loss.item<double>();
  stats.actor_loss = actor_loss.item<double>();
  stats.mean_advantage = advantage.mean().item<double>();
  stats.mean_weight = weight.mean().item<double>();
  return stats;
}

IqlStats IqlAgent::behaviour_cloning_update(const TransitionBatch& b) {
  auto actor_loss = -log_prob(b.obs, b.action).mean();
  step(*actor_opt_, actor_loss);
  IqlStats stats;
  stats.actor_loss = actor_loss.item<double>();
  stats.mean_weight = 1;
  return stats;
}

template <typename F>
void IqlAgent::for_each_part(F&& f) {
  f("actor", *actor_);
  f("critic", *critic_);
  f("critic_target", *critic_target_);
  f("value", *value_);
  f("actor_opt", *actor_opt_);
  f("critic_opt", *critic_opt_);
  f("value_opt", *value_opt_);
}

void IqlAgent::save(torch::serialize::OutputArchive& a) const {
  const_cast<IqlAgent*>(this)->for_each_part([&](const char* key, const auto& part) {
    torch::serialize::OutputArchive sub;
    part.save(sub);
    a.write(key, sub);
  });
}

void IqlAgent::load(torch::serialize::InputArchive& a) {
  for_each_part([&](const char* key, auto& part) {
    torch::serialize::InputArchive sub;
    a.read(key, sub);
    part.load(sub);
  });
}

}  // namespace erlvlm::rl
