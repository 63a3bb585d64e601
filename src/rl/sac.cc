#include "erlvlm/rl/sac.h"

#include <algorithm>
#include <cmath>

#include "erlvlm/core/error.h"
#include "erlvlm/rl/dense.h"
#include "erlvlm/rl/sac_autograd.h"
#include "erlvlm/rl/sac_gradients.h"
#include "vector_kernels.h"

namespace erlvlm::rl {
namespace {

// PEBBLE's weight_init: orthogonal weights, zero biases.
void orthogonal_init(torch::Tensor weight, torch::Tensor bias) {
  torch::NoGradGuard g;
  torch::nn::init::orthogonal_(weight);
  bias.zero_();
}

}  // namespace

void soft_update(TwinCritic& target, const TwinCritic& source, double tau) {
  torch::NoGradGuard g;
  auto tp = target->parameters();
  auto sp = source->parameters();
  for (size_t i = 0; i < tp.size(); ++i) tp[i].mul_(1.0 - tau).add_(sp[i], tau);
}

void copy_params(TwinCritic& target, const TwinCritic& source) {
  torch::NoGradGuard g;
  auto tp = target->parameters();
  auto sp = source->parameters();
  for (size_t i = 0; i < tp.size(); ++i) tp[i].copy_(sp[i]);
}

TwinCriticImpl::TwinCriticImpl(int64_t obs_dim, int64_t action_dim, int64_t hidden, int64_t layers) {
  int64_t in = obs_dim + action_dim;
  std::vector<int64_t> sizes{in};
  for (int64_t l = 0; l < layers; ++l) sizes.push_back(hidden);
  sizes.push_back(1);
  for (size_t l = 0; l + 1 < sizes.size(); ++l) {
    // Weight [2, in, out]: each of the two Q nets initialised like its own nn.Linear.
    auto w = torch::empty({2, sizes[l], sizes[l + 1]});
    auto b = torch::empty({2, 1, sizes[l + 1]});
    for (int q = 0; q < 2; ++q) {
      auto wt = torch::empty({sizes[l + 1], sizes[l]});
      auto bt = torch::empty({sizes[l + 1]});
      orthogonal_init(wt, bt);
      torch::NoGradGuard g;
      w[q].copy_(wt.t());
      b[q][0].copy_(bt);
    }
    weights.push_back(register_parameter("w" + std::to_string(l), w));
    biases.push_back(register_parameter("b" + std::to_string(l), b));
  }
}

torch::Tensor TwinCriticImpl::forward(const torch::Tensor& obs, const torch::Tensor& action) {
  auto x = torch::cat({obs, action}, 1).unsqueeze(0).expand({2, -1, -1});
  for (size_t l = 0; l < weights.size(); ++l) {
    x = grouped_linear(x, weights[l], biases[l]);
    if (l + 1 < weights.size()) x = torch::relu(x);
  }
  return x;
}

ActorImpl::ActorImpl(int64_t obs_dim, int64_t action_dim, int64_t hidden, int64_t layers,
                     double lo, double hi)
    : log_std_min(lo), log_std_max(hi) {
  trunk = torch::nn::Sequential();
  int64_t in = obs_dim;
  for (int64_t l = 0; l < layers; ++l) {
    trunk->push_back(torch::nn::Linear(in, hidden));
    trunk->push_back(torch::nn::ReLU());
    in = hidden;
  }
  trunk->push_back(torch::nn::Linear(in, 2 * action_dim));
  register_module("trunk", trunk);
  for (auto& m : trunk->modules(false))
    if (auto* lin = m->as<torch::nn::Linear>()) orthogonal_init(lin->weight, lin->bias);
}

std::pair<torch::Tensor, torch::Tensor> ActorImpl::as_group(const torch::Tensor& weight, const torch::Tensor& bias) {
  return {weight.t().unsqueeze(0), bias.view({1, 1, -1})};
}

std::pair<torch::Tensor, torch::Tensor> ActorImpl::forward(const torch::Tensor& obs) {
  // The trunk's Linear layers through grouped_linear (oneDNN), as one group: same parameters.
  auto x = obs.unsqueeze(0);
  for (const auto& m : trunk->children()) {
    if (auto* lin = m->as<torch::nn::Linear>()) {
      const auto [w, b] = as_group(lin->weight, lin->bias);
      x = grouped_linear(x, w, b);
    } else {
      x = torch::relu(x);
    }
  }
  auto out = x.squeeze(0).chunk(2, -1);
  // log std squashed into [min, max] by tanh, as in PEBBLE's DiagGaussianActor.
  auto log_std = log_std_min + 0.5 * (log_std_max - log_std_min) * (torch::tanh(out[1]) + 1);
  return {out[0], log_std};
}

SacAgent::SacAgent(int64_t obs_dim, int64_t action_dim, const SacSettings& s, uint64_t seed)
    : obs_dim_(obs_dim), action_dim_(action_dim), settings_(s), rng_(seed) {
  torch::manual_seed(seed);
  actor_ = Actor(obs_dim, action_dim, s.hidden, s.hidden_layers, s.log_std_min, s.log_std_max);
  log_alpha_ = torch::full({1}, std::log(s.init_temperature)).requires_grad_(true);
  auto adam = [&](std::vector<torch::Tensor> p, double lr) {
    return std::make_unique<torch::optim::Adam>(std::move(p),
                                                torch::optim::AdamOptions(lr).betas(std::make_tuple(0.9, 0.999)));
  };
  actor_opt_ = adam(actor_->parameters(), s.lr);
  alpha_opt_ = adam({log_alpha_}, s.alpha_lr);
  reset_critic();
  if (s.gradients == SacGradientsKind::Autograd)
    gradients_ = std::make_unique<AutogradSacLosses>();
  else
    gradients_ = std::make_unique<SacGradients>();
}

SacAgent::~SacAgent() = default;

void SacAgent::reset_critic() {
  critic_ = TwinCritic(obs_dim_, action_dim_, settings_.hidden, settings_.hidden_layers);
  critic_target_ = TwinCritic(obs_dim_, action_dim_, settings_.hidden, settings_.hidden_layers);
  copy_params(critic_target_, critic_);
  for (auto& p : critic_target_->parameters()) p.set_requires_grad(false);
  critic_opt_ = std::make_unique<torch::optim::Adam>(
      critic_->parameters(),
      torch::optim::AdamOptions(settings_.lr).betas(std::make_tuple(0.9, 0.999)));
}

double SacAgent::alpha() const { return std::exp(log_alpha_.item<double>()); }

void SacAgent::act(const float* obs, float* action, bool sample) {
  // The same function as ActorImpl::forward, in plain loops: through torch's operators a
  // batch-1 forward is per-operator overhead, not arithmetic (bench_rl).
  c10::InferenceMode guard;
  // One pass over the trunk as built (Linear, ReLU, ..., Linear), alternating two buffers.
  const float* x = obs;
  int64_t in = obs_dim_;
  int next = 0;
  for (const auto& m : actor_->trunk->children()) {
    if (auto* lin = m->as<torch::nn::Linear>()) {
      std::vector<float>& y = act_scratch_[next];
      const int64_t width = lin->weight.size(0);
      y.resize(width);
      kernels::linear_vector(y.data(), lin->weight.data_ptr<float>(), lin->bias.data_ptr<float>(), x, width, in);
      x = y.data();
      in = width;
      next = 1 - next;
    } else {  // ReLU, in place on the last Linear's output (the trunk starts with a Linear)
      float* h = act_scratch_[1 - next].data();
      for (int64_t i = 0; i < in; ++i) h[i] = std::max(h[i], 0.0f);
    }
  }
  // x: [mu, raw log std]; log std squashed into [min, max] as in ActorImpl::forward.
  const ActorImpl& a = *actor_;
  std::normal_distribution<float> normal;  // our own stream (not torch's), so runs reproduce
  for (int64_t i = 0; i < action_dim_; ++i) {
    float u = x[i];
    if (sample) {
      const float log_std = static_cast<float>(a.log_std_min + 0.5 * (a.log_std_max - a.log_std_min) *
                                                                   (std::tanh(x[action_dim_ + i]) + 1));
      u += normal(rng_) * std::exp(log_std);
    }
    action[i] = std::clamp(std::tanh(u), -1.0f, 1.0f);
  }
}

SacStats SacAgent::update_from(const TransitionBatch& b, const torch::Tensor& reward, int64_t step) {
  // The losses' gradients from gradients_ (by hand or through autograd), parameters updated in
  // place by the fused Adam step.
  torch::NoGradGuard no_grad;
  SacStats stats;
  const double alpha_now = log_alpha_.exp().item<float>();
  stats.critic_loss = gradients_->critic_loss(actor_, critic_, critic_target_, b, reward, alpha_now,
                                              settings_.discount);
  adam_step(*critic_opt_, gradients_->critic_grads());

  if (step % settings_.actor_update_frequency == 0) {
    const auto actor = gradients_->actor_loss(actor_, critic_, b.obs, alpha_now);
    adam_step(*actor_opt_, gradients_->actor_grads());
    stats.actor_loss = actor.loss;
    stats.entropy = -actor.mean_log_prob;
    if (settings_.learnable_temperature) {
      // d/d log alpha of mean(alpha (-log pi - target entropy)), alpha = exp(log alpha).
      const double target_entropy = -static_cast<double>(action_dim_);
      adam_step(*alpha_opt_, {torch::full({1}, alpha_now * (-actor.mean_log_prob - target_entropy))});
    }
  }
  if (step % settings_.critic_target_update_frequency == 0)
    soft_update(critic_target_, critic_, settings_.critic_tau);
  stats.alpha = alpha();
  stats.batch_reward = reward.mean().item<double>();
  return stats;
}

SacStats SacAgent::update(ReplayBuffer& buffer, int64_t step) {
  const auto& b = buffer.sample(settings_.batch_size, rng_);
  return update_from(b, b.reward, step);
}

SacStats SacAgent::update_state_entropy(ReplayBuffer& buffer, int64_t step, int64_t k) {
  const auto& b = buffer.sample(settings_.batch_size, rng_);
  auto entropy = knn_distance(b.obs, buffer.observations(), k).unsqueeze(1);
  entropy_stats_.update(entropy);
  return update_from(b, entropy / entropy_stats_.std(), step);
}

void SacAgent::save(torch::serialize::OutputArchive& a) const {
  torch::serialize::OutputArchive actor, critic, target;
  actor_->save(actor);
  critic_->save(critic);
  critic_target_->save(target);
  a.write("actor", actor);
  a.write("critic", critic);
  a.write("critic_target", target);
  a.write("log_alpha", log_alpha_.detach());
  torch::serialize::OutputArchive ao, co, lo;
  actor_opt_->save(ao);
  critic_opt_->save(co);
  alpha_opt_->save(lo);
  a.write("actor_opt", ao);
  a.write("critic_opt", co);
  a.write("alpha_opt", lo);
  a.write("entropy_stats", torch::tensor({entropy_stats_.mean, entropy_stats_.var, entropy_stats_.count},
                                         torch::kFloat64));
}

void SacAgent::load(torch::serialize::InputArchive& a) {
  torch::serialize::InputArchive actor, critic, target, ao, co, lo;
  a.read("actor", actor);
  a.read("critic", critic);
  a.read("critic_target", target);
  actor_->load(actor);
  critic_->load(critic);
  critic_target_->load(target);
  torch::Tensor la, es;
  a.read("log_alpha", la);
  {
    torch::NoGradGuard g;
    log_alpha_.copy_(la);
  }
  a.read("actor_opt", ao);
  a.read("critic_opt", co);
  a.read("alpha_opt", lo);
  actor_opt_->load(ao);
  critic_opt_->load(co);
  alpha_opt_->load(lo);
  a.read("entropy_stats", es);
  entropy_stats_.mean = es[0].item<double>();
  entropy_stats_.var = es[1].item<double>();
  entropy_stats_.count = es[2].item<double>();
}

}  // namespace erlvlm::rl
