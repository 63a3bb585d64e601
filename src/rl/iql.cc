#include "erlvlm/rl/iql.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace erlvlm::rl {

torch::Tensor expectile_loss(const torch::Tensor& u, double tau) {
  const auto weight = torch::where(u < 0, torch::full_like(u, 1.0 - tau), torch::full_like(u, tau));
  return (weight * u.pow(2)).mean();
}

std::vector<double> inverse_frequency_weights(const torch::Tensor& labels, int64_t classes) {
  auto counts = torch::bincount(labels.flatten().to(torch::kInt64), {}, classes).to(torch::kFloat64);
  const double n = counts.sum().item<double>();
  std::vector<double> w(static_cast<size_t>(classes), 0.0);
  for (int64_t c = 0; c < classes; ++c) {
    const double nc = counts[c].item<double>();
    if (nc > 0) w[static_cast<size_t>(c)] = n / (static_cast<double>(classes) * nc);
  }
  return w;
}

torch::Tensor gripper_labels(const torch::Tensor& actions) {
  return (actions.select(-1, actions.size(-1) - 1) > 0).to(torch::kInt64);
}

namespace {
torch::nn::Sequential mlp(int64_t in, int64_t hidden, int64_t layers, int64_t out) {
  torch::nn::Sequential net;
  for (int64_t l = 0; l < layers; ++l) {
    net->push_back(torch::nn::Linear(l == 0 ? in : hidden, hidden));
    net->push_back(torch::nn::ReLU());
  }
  net->push_back(torch::nn::Linear(layers == 0 ? in : hidden, out));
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

IqlStats stats_of(const torch::Tensor& value_loss, const torch::Tensor& critic_loss, const torch::Tensor& actor_loss,
                  const torch::Tensor& advantage, const torch::Tensor& weight) {
  IqlStats stats;
  stats.value_loss = value_loss.item<double>();
  stats.critic_loss = critic_loss.item<double>();
  stats.actor_loss = actor_loss.item<double>();
  stats.mean_advantage = advantage.mean().item<double>();
  stats.mean_weight = weight.mean().item<double>();
  return stats;
}

// Behaviour cloning: one step of the policy's loss, every weight 1.
IqlStats cloning_step(torch::optim::Adam& optimizer, const torch::Tensor& loss) {
  step(optimizer, loss);
  IqlStats stats;
  stats.actor_loss = loss.item<double>();
  stats.mean_weight = 1;
  return stats;
}

// Each named part (`each(f)` calls f(name, part) for every net and optimiser) in its sub-archive.
template <typename ForEach>
void save_parts(ForEach&& each, torch::serialize::OutputArchive& a) {
  each([&](const char* key, const auto& part) {
    torch::serialize::OutputArchive sub;
    part.save(sub);
    a.write(key, sub);
  });
}

template <typename ForEach>
void load_parts(ForEach&& each, torch::serialize::InputArchive& a) {
  each([&](const char* key, auto& part) {
    torch::serialize::InputArchive sub;
    a.read(key, sub);
    part.load(sub);
  });
}

void polyak_update(torch::nn::Sequential& target, const torch::nn::Sequential& source, double tau) {
  torch::NoGradGuard no_grad;
  auto t = target->parameters();
  auto s = source->parameters();
  for (size_t i = 0; i < t.size(); ++i) t[i].mul_(1.0 - tau).add_(s[i], tau);
}

torch::nn::Sequential frozen_copy(const torch::nn::Sequential& source, int64_t in, int64_t hidden, int64_t layers,
                                  int64_t out) {
  auto copy = mlp(in, hidden, layers, out);
  polyak_update(copy, source, 1.0);
  for (auto& p : copy->parameters()) p.set_requires_grad(false);
  return copy;
}
}  // namespace

IqlAgent::IqlAgent(int64_t obs_dim, int64_t action_dim, const IqlSettings& s, uint64_t seed)
    : obs_dim_(obs_dim),
      action_dim_(action_dim),
      gaussian_dim_(s.discrete_gripper ? action_dim - 1 : action_dim),
      settings_(s),
      rng_(seed) {
  if (s.discrete_gripper && (action_dim < 2 || s.gripper_class_weights.size() != 2))
    throw std::invalid_argument("IqlAgent: a discrete gripper needs >= 2 action dimensions and 2 class weights");
  torch::manual_seed(seed);
  actor_ = Actor(obs_dim, gaussian_dim_, s.hidden, s.hidden_layers, s.log_std_min, s.log_std_max);
  critic_ = TwinCritic(obs_dim, action_dim, s.hidden, s.hidden_layers);
  critic_target_ = TwinCritic(obs_dim, action_dim, s.hidden, s.hidden_layers);
  copy_params(critic_target_, critic_);
  for (auto& p : critic_target_->parameters()) p.set_requires_grad(false);
  value_ = mlp(obs_dim, s.hidden, s.hidden_layers, 1);
  auto policy_params = actor_->parameters();
  if (s.discrete_gripper) {
    gripper_ = mlp(obs_dim, s.hidden, s.hidden_layers, 2);
    for (auto& p : gripper_->parameters()) policy_params.push_back(p);
    gripper_weights_ = torch::tensor(s.gripper_class_weights, torch::kFloat32);
  }
  actor_opt_ = adam(policy_params, s.lr);
  critic_opt_ = adam(critic_->parameters(), s.lr);
  value_opt_ = adam(value_->parameters(), s.lr);
}

torch::Tensor IqlAgent::value(const torch::Tensor& obs) { return value_->forward(obs); }

std::pair<torch::Tensor, torch::Tensor> IqlAgent::log_prob_parts(const torch::Tensor& obs, const torch::Tensor& action) {
  auto [mu, log_std] = actor_->forward(obs);
  const double edge = 1.0 - 1e-6;
  auto a = action.slice(-1, 0, gaussian_dim_).clamp(-edge, edge);
  auto pre_tanh = torch::atanh(a);
  auto z = (pre_tanh - mu) * torch::exp(-log_std);
  auto gaussian = -0.5 * z.pow(2) - log_std - 0.5 * std::log(2 * M_PI);
  // log |d tanh / d pre| = log(1 - a^2).
  auto continuous = (gaussian - torch::log1p(-a.pow(2) + 1e-12)).sum(-1, true);
  if (!settings_.discrete_gripper) return {continuous, torch::zeros_like(continuous)};
  auto log_p = torch::log_softmax(gripper_->forward(obs), -1);
  return {continuous, log_p.gather(-1, gripper_labels(action).unsqueeze(-1))};
}

torch::Tensor IqlAgent::log_prob(const torch::Tensor& obs, const torch::Tensor& action) {
  auto [continuous, gripper] = log_prob_parts(obs, action);
  return continuous + gripper;
}

torch::Tensor IqlAgent::weighted_log_likelihood(const torch::Tensor& obs, const torch::Tensor& action) {
  auto [continuous, gripper] = log_prob_parts(obs, action);
  if (!settings_.discrete_gripper) return continuous;
  return continuous + gripper_weights_.index({gripper_labels(action)}).unsqueeze(-1) * gripper;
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
  for (int64_t i = 0; i < gaussian_dim_; ++i) {
    const float u = sample ? m[i] + normal(rng_) * std::exp(s[i]) : m[i];
    action[i] = std::clamp(std::tanh(u), -1.0f, 1.0f);
  }
  if (!settings_.discrete_gripper) return;
  auto p = torch::softmax(gripper_->forward(o), -1)[0];
  const double close = p[1].item<double>();
  const bool closed = sample ? std::uniform_real_distribution<double>()(rng_) < close : close > 0.5;
  action[action_dim_ - 1] = closed ? 1.0f : -1.0f;
}

IqlStats IqlAgent::update(ReplayBuffer& buffer) { return update_on(buffer.sample(settings_.batch_size, rng_)); }

IqlStats IqlAgent::update_on(const TransitionBatch& b) {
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
  auto actor_loss = -(weight * weighted_log_likelihood(b.obs, b.action)).mean();
  step(*actor_opt_, actor_loss);

  return stats_of(value_loss, critic_loss, actor_loss, advantage, weight);
}

IqlStats IqlAgent::behaviour_cloning_update(const TransitionBatch& b) {
  return cloning_step(*actor_opt_, -weighted_log_likelihood(b.obs, b.action).mean());
}

template <typename F>
void IqlAgent::for_each_part(F&& f) {
  f("actor", *actor_);
  f("critic", *critic_);
  f("critic_target", *critic_target_);
  f("value", *value_);
  if (gripper_) f("gripper", *gripper_);
  f("actor_opt", *actor_opt_);
  f("critic_opt", *critic_opt_);
  f("value_opt", *value_opt_);
}

void IqlAgent::save(torch::serialize::OutputArchive& a) const {
  save_parts([this](auto&& f) { const_cast<IqlAgent*>(this)->for_each_part(f); }, a);
}

void IqlAgent::load(torch::serialize::InputArchive& a) {
  load_parts([this](auto&& f) { for_each_part(f); }, a);
}

DiscreteIqlAgent::DiscreteIqlAgent(int64_t obs_dim, int64_t num_actions, const IqlSettings& s, uint64_t seed)
    : obs_dim_(obs_dim), num_actions_(num_actions), settings_(s), rng_(seed) {
  if (num_actions < 2) throw std::invalid_argument("DiscreteIqlAgent: needs >= 2 actions");
  torch::manual_seed(seed);
  policy_ = mlp(obs_dim, s.hidden, s.hidden_layers, num_actions);
  value_ = mlp(obs_dim, s.hidden, s.hidden_layers, 1);
  q1_ = mlp(obs_dim, s.hidden, s.hidden_layers, num_actions);
  q2_ = mlp(obs_dim, s.hidden, s.hidden_layers, num_actions);
  q1_target_ = frozen_copy(q1_, obs_dim, s.hidden, s.hidden_layers, num_actions);
  q2_target_ = frozen_copy(q2_, obs_dim, s.hidden, s.hidden_layers, num_actions);
  action_weights_ = torch::ones({num_actions});
  policy_opt_ = adam(policy_->parameters(), s.lr);
  auto q_params = q1_->parameters();
  for (auto& p : q2_->parameters()) q_params.push_back(p);
  q_opt_ = adam(q_params, s.lr);
  value_opt_ = adam(value_->parameters(), s.lr);
}

void DiscreteIqlAgent::set_action_weights(const std::vector<double>& weights) {
  if (static_cast<int64_t>(weights.size()) != num_actions_)
    throw std::invalid_argument("DiscreteIqlAgent: one weight per action");
  action_weights_ = torch::tensor(weights, torch::kFloat32);
}

torch::Tensor DiscreteIqlAgent::action_probs(const torch::Tensor& obs) { return torch::softmax(policy_->forward(obs), -1); }
torch::Tensor DiscreteIqlAgent::value(const torch::Tensor& obs) { return value_->forward(obs); }
torch::Tensor DiscreteIqlAgent::q_values(const torch::Tensor& obs) {
  return torch::min(q1_->forward(obs), q2_->forward(obs));
}

int64_t DiscreteIqlAgent::act(const float* obs, bool sample) {
  torch::NoGradGuard no_grad;
  auto o = torch::from_blob(const_cast<float*>(obs), {1, obs_dim_}, torch::kFloat32);
  auto p = action_probs(o)[0].to(torch::kFloat64).contiguous();
  const double* probs = p.data_ptr<double>();
  if (!sample) return std::max_element(probs, probs + num_actions_) - probs;
  return std::discrete_distribution<int64_t>(probs, probs + num_actions_)(rng_);
}

torch::Tensor DiscreteIqlAgent::weighted_log_likelihood(const torch::Tensor& obs, const torch::Tensor& index) {
  auto log_p = torch::log_softmax(policy_->forward(obs), -1).gather(-1, index);
  return action_weights_.index({index.squeeze(-1)}).unsqueeze(-1) * log_p;
}

torch::Tensor DiscreteIqlAgent::action_index(const torch::Tensor& actions) const {
  return actions.select(-1, 0).round().to(torch::kInt64).clamp(0, num_actions_ - 1).unsqueeze(-1);
}

IqlStats DiscreteIqlAgent::update(ReplayBuffer& buffer) { return update_on(buffer.sample(settings_.batch_size, rng_)); }

IqlStats DiscreteIqlAgent::update_on(const TransitionBatch& b) {
  auto index = action_index(b.action);
  torch::Tensor target_q;
  {
    torch::NoGradGuard no_grad;
    target_q = torch::min(q1_target_->forward(b.obs), q2_target_->forward(b.obs)).gather(-1, index);
  }
  auto value_loss = expectile_loss(target_q - value_->forward(b.obs), settings_.expectile);
  step(*value_opt_, value_loss);

  torch::Tensor y;
  {
    torch::NoGradGuard no_grad;
    y = b.reward + settings_.discount * b.not_done_no_max * value_->forward(b.next_obs);
  }
  auto critic_loss = (q1_->forward(b.obs).gather(-1, index) - y).pow(2).mean() +
                     (q2_->forward(b.obs).gather(-1, index) - y).pow(2).mean();
  step(*q_opt_, critic_loss);
  polyak_update(q1_target_, q1_, settings_.target_tau);
  polyak_update(q2_target_, q2_, settings_.target_tau);

  torch::Tensor weight, advantage;
  {
    torch::NoGradGuard no_grad;
    advantage = target_q - value_->forward(b.obs);
    weight = torch::exp(settings_.beta * advantage).clamp_max(settings_.max_weight);
  }
  auto actor_loss = -(weight * weighted_log_likelihood(b.obs, index)).mean();
  step(*policy_opt_, actor_loss);

  return stats_of(value_loss, critic_loss, actor_loss, advantage, weight);
}

IqlStats DiscreteIqlAgent::behaviour_cloning_update(const TransitionBatch& b) {
  return cloning_step(*policy_opt_, -weighted_log_likelihood(b.obs, action_index(b.action)).mean());
}

template <typename F>
void DiscreteIqlAgent::for_each_part(F&& f) {
  f("policy", *policy_);
  f("value", *value_);
  f("q1", *q1_);
  f("q2", *q2_);
  f("q1_target", *q1_target_);
  f("q2_target", *q2_target_);
  f("policy_opt", *policy_opt_);
  f("q_opt", *q_opt_);
  f("value_opt", *value_opt_);
}

void DiscreteIqlAgent::save(torch::serialize::OutputArchive& a) const {
  save_parts([this](auto&& f) { const_cast<DiscreteIqlAgent*>(this)->for_each_part(f); }, a);
}

void DiscreteIqlAgent::load(torch::serialize::InputArchive& a) {
  load_parts([this](auto&& f) { for_each_part(f); }, a);
}

}  // namespace erlvlm::rl
