#include "erlvlm/rl/sac_autograd.h"

#include <cmath>

namespace erlvlm::rl {

torch::Tensor sample_action(Actor& actor, const torch::Tensor& obs, torch::Tensor* log_prob) {
  auto [mu, log_std] = actor->forward(obs);
  auto pre_tanh = mu + torch::randn_like(mu) * log_std.exp();
  // log N(pre; mu, std), minus log |d tanh / d pre| = 2 (log 2 - pre - softplus(-2 pre)).
  auto z = (pre_tanh - mu) * torch::exp(-log_std);
  auto gaussian = -0.5 * z.pow(2) - log_std - 0.5 * std::log(2 * M_PI);
  auto squash = 2.0 * (std::log(2.0) - pre_tanh - torch::softplus(-2.0 * pre_tanh));
  *log_prob = (gaussian - squash).sum(-1, true);
  return torch::tanh(pre_tanh);
}

namespace {
// Gradients of `loss` with respect to `params`, leaving the parameters' own .grad untouched.
std::vector<torch::Tensor> gradients_of(const torch::Tensor& loss, const std::vector<torch::Tensor>& params) {
  return torch::autograd::grad({loss}, params);
}
}  // namespace

double AutogradSacLosses::critic_loss(Actor& actor, TwinCritic& critic, TwinCritic& target,
                                      const TransitionBatch& batch, const torch::Tensor& reward, double alpha,
                                      double discount) {
  torch::AutoGradMode enable(true);
  torch::Tensor target_q;
  {
    torch::NoGradGuard no_grad;
    torch::Tensor next_log_prob;
    auto next_action = sample_action(actor, batch.next_obs, &next_log_prob);
    auto next_q = target->forward(batch.next_obs, next_action);
    target_q = reward + batch.not_done_no_max * discount * (torch::min(next_q[0], next_q[1]) - alpha * next_log_prob);
  }
  auto q = critic->forward(batch.obs, batch.action);             // [2, B, 1]
  auto loss = (q - target_q.unsqueeze(0)).pow(2).mean({1, 2}).sum();  // both Q nets' MSE
  critic_grads_ = gradients_of(loss, critic->parameters());
  return loss.item<double>();
}

SacLosses::ActorLoss AutogradSacLosses::actor_loss(Actor& actor, TwinCritic& critic, const torch::Tensor& obs,
                                                   double alpha) {
  torch::AutoGradMode enable(true);
  torch::Tensor log_prob;
  auto action = sample_action(actor, obs, &log_prob);
  auto q = critic->forward(obs, action);
  auto loss = (alpha * log_prob - torch::min(q[0], q[1])).mean();
  actor_grads_ = gradients_of(loss, actor->parameters());
  return {loss.item<double>(), log_prob.mean().item<double>()};
}

}  // namespace erlvlm::rl
