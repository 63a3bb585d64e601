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
#include <vector>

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
  // The last action dimension as a discrete gripper (open: a <= 0, close: a > 0) with its own
  // classifier head, as the paper's robot policy has it; the Gaussian covers the other dimensions.
  bool discrete_gripper = false;
  // The gripper loss's weight per class {open, close}: inverse_frequency_weights of the data's
  // labels (the paper weights its imbalanced gripper labels so).
  std::vector<double> gripper_class_weights{1.0, 1.0};
};

struct IqlStats {
  double value_loss = 0, critic_loss = 0, actor_loss = 0, mean_advantage = 0, mean_weight = 0;
};

// |tau - 1(u < 0)| u^2, averaged: the expectile regression loss of residuals u = target - V.
torch::Tensor expectile_loss(const torch::Tensor& u, double tau);

// w_c = N / (K N_c) for the K classes of `labels` (integers in [0, K)): each class then weighs
// as much in a loss as the others together; 0 for a class the labels lack.
std::vector<double> inverse_frequency_weights(const torch::Tensor& labels, int64_t classes);
// The discrete gripper's class of actions [B, A] (last dimension): 1 (close) where a > 0, else 0.
torch::Tensor gripper_labels(const torch::Tensor& actions);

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

  // log pi(a|s) at the data's actions [B, 1]: the tanh-squashed Gaussian's (actions clamped
  // inside (-1, 1)), plus with discrete_gripper the gripper class's log-probability.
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
  // log pi(a|s) with the gripper term weighted by its class's weight: what AWR and BC maximise.
  torch::Tensor weighted_log_likelihood(const torch::Tensor& obs, const torch::Tensor& action);
  // The Gaussian's and the gripper's log-probabilities [B, 1] each (the latter 0 without one).
  std::pair<torch::Tensor, torch::Tensor> log_prob_parts(const torch::Tensor& obs, const torch::Tensor& action);
  int64_t obs_dim_, action_dim_;
  int64_t gaussian_dim_;  // action dimensions the Gaussian covers
  torch::Tensor gripper_weights_;  // [2]
  IqlSettings settings_;
  Actor actor_{nullptr};
  TwinCritic critic_{nullptr}, critic_target_{nullptr};
  torch::nn::Sequential value_{nullptr};
  torch::nn::Sequential gripper_{nullptr};  // obs -> 2 logits (open, close); discrete_gripper only
  std::unique_ptr<torch::optim::Adam> actor_opt_, critic_opt_, value_opt_;
  std::mt19937_64 rng_;
};

// IQL over K discrete actions (ALFRED-style: the paper's online learner there, tau 0.5, beta 5):
// twin Q(s) heads with K outputs read at the data's action, V(s) the tau-expectile of
// min Q_target(s, a), a categorical policy fitted by advantage-weighted regression. An action is
// its index, stored as a float in the replay buffer's one action dimension.
class DiscreteIqlAgent {
 public:
  DiscreteIqlAgent(int64_t obs_dim, int64_t num_actions, const IqlSettings& settings, uint64_t seed);

  // The most probable action (evaluation) or a sample from the policy (online exploration).
  int64_t act(const float* obs, bool sample);
  IqlStats update(ReplayBuffer& buffer);
  IqlStats update_on(const TransitionBatch& batch);
  // Behaviour cloning with the same policy (every advantage weight 1).
  IqlStats behaviour_cloning_update(const TransitionBatch& batch);
  // Weights of the policy's loss per action (inverse_frequency_weights of the data's actions
  // for imbalanced data); every weight 1 by default.
  void set_action_weights(const std::vector<double>& weights);

  torch::Tensor action_probs(const torch::Tensor& obs);  // [B, K]
  torch::Tensor q_values(const torch::Tensor& obs);      // [B, K], min of the twin heads
  torch::Tensor value(const torch::Tensor& obs);
  int64_t num_actions() const { return num_actions_; }
  void save(torch::serialize::OutputArchive& archive) const;
  void load(torch::serialize::InputArchive& archive);
  std::mt19937_64& rng() { return rng_; }

 private:
  template <typename F>
  void for_each_part(F&& f);
  torch::Tensor weighted_log_likelihood(const torch::Tensor& obs, const torch::Tensor& action_index);
  // The buffer's float action [B, 1] as indices [B, 1].
  torch::Tensor action_index(const torch::Tensor& actions) const;
  int64_t obs_dim_, num_actions_;
  IqlSettings settings_;
  torch::nn::Sequential policy_{nullptr}, value_{nullptr};
  torch::nn::Sequential q1_{nullptr}, q2_{nullptr}, q1_target_{nullptr}, q2_target_{nullptr};
  torch::Tensor action_weights_;  // [K]
  std::unique_ptr<torch::optim::Adam> policy_opt_, q_opt_, value_opt_;
  std::mt19937_64 rng_;
};

}  // namespace erlvlm::rl
