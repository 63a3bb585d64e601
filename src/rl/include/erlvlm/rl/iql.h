#pragma once
// Implicit Q-Learning (Kostrikov et al., ICLR 2022): the paper's learner offline (real robot,
// tau = 0.7, beta = 3) and online in ALFRED (tau = 0.5, beta = 5). It never queries the policy
// for an action it did not see in the data:
//   V(s)    fits the tau-expectile of min(Q_target1, Q_target2)(s, a) over the data's actions,
//   Q_i(s,a) fits r + discount * not_done * V(s'),
//   pi      is advantage-weighted regression: maximise mean(w log pi(a|s)) with
//           w = min(exp(beta (Q_target(s, a) - V(s))), max_weight).
// Written with autograd, as the textbook writes it; state-based MLPs (the paper's ALFRED and
// robot policies were transformers: docs/RESULTS.md).
#include <torch/torch.h>

#include <random>

#include "erlvlm/rl/replay_buffer.h"
#include "erlvlm/rl/sac.h"

namespace erlvlm::rl {

struct IqlSettings {
  int64_t hidden = 256;
  int64_t hidden_layers = 2;
  double lr = 1e-4;           // every net (the paper's robot table)
  double discount = 0.99;
  double expectile = 0.7;     // tau; 0.5 makes V the mean: ordinary off-policy evaluation
  double beta = 3.0;          // advantage inverse temperature
  double max_weight = 100.0;  // exp-advantage clipping
  double target_tau = 0.005;  // Polyak averaging of the target Q nets
  int64_t batch_size = 256;
  double log_std_min = -5, log_std_max = 2;
};

struct IqlStats {
  double value_loss = 0, critic_loss = 0, actor_loss = 0, mean_advantage = 0, mean_weight = 0;
};

// |tau - 1(u < 0)| u^2, averaged: the expectile regression loss of residuals u = target - V.
torch::Tensor expectile_loss(const torch::Tensor& u, double tau);

class IqlAgent {
 public:
  IqlAgent(int64_t obs_dim, int64_t action_dim, const IqlSettings& settings, uint64_t seed);

  // One action in [-1, 1]^A: the policy's mean (evaluation) or a sample (online exploration).
  void act(const float* obs, float* action, bool sample);
  // One step of each loss on a batch from `buffer` (uniform, with replacement).
  IqlStats update(ReplayBuffer& buffer);
  IqlStats update_on(const TransitionBatch& batch);
  // Behaviour cloning with the same policy: maximise mean(log pi(a|s)), every weight 1 (the
  // paper's BC baseline); V and Q are left alone.
  IqlStats behaviour_cloning_update(const TransitionBatch& batch);

  // log pi(a|s) of the tanh-squashed Gaussian at the data's actions (clamped inside (-1, 1)).
  torch::Tensor log_prob(const torch::Tensor& obs, const torch::Tensor& action);
  torch::Tensor value(const torch::Tensor& obs);

  const IqlSettings& settings() const { return settings_; }
  void save(torch::serialize::OutputArchive& archive) const;
  void load(torch::serialize::InputArchive& archive);
  std::mt19937_64& rng() { return rng_; }

 private:
  // The nets and optimisers by archive name, listed once for save and load.
  template <typename F>
  void for_each_part(F&& f);
  int64_t obs_dim_, action_dim_;
  IqlSettings settings_;
  Actor actor_{nullptr};
  TwinCritic critic_{nullptr}, critic_target_{nullptr};
  torch::nn::Sequential value_{nullptr};
  std::unique_ptr<torch::optim::Adam> actor_opt_, critic_opt_, value_opt_;
  std::mt19937_64 rng_;
};

}  // namespace erlvlm::rl
