#pragma once
// Soft actor-critic with the paper's MetaWorld settings (appendix B, table 3): 3 x 256 actor and
// critic, batch 512, lr 3e-4, Adam (0.9, 0.999), initial temperature 0.1 (learned, target
// entropy -|A|), discount 0.99, critic tau 0.005, target update every 2 steps. (The reference's
// sac_metaworld.yaml says lr 1e-4; we follow the paper.) PEBBLE's unsupervised phase uses
// update_state_entropy(), which replaces the reward by the k-NN state entropy.
#include <torch/torch.h>

#include <memory>
#include <random>

#include "erlvlm/rl/replay_buffer.h"
#include "erlvlm/rl/state_entropy.h"

namespace erlvlm::rl {

// How an update computes the losses' gradients: by hand (SacGradients, fast) or through
// autograd (AutogradSacLosses, the readable formulation); the same results to float rounding.
enum class SacGradientsKind { Derived, Autograd };

struct SacSettings {
  int64_t hidden = 256;
  int64_t hidden_layers = 3;
  double lr = 3e-4;            // actor and critic
  double alpha_lr = 1e-4;      // the temperature (PEBBLE's and ERL-VLM's sac.yaml)
  double init_temperature = 0.1;
  bool learnable_temperature = true;
  double discount = 0.99;
  double critic_tau = 0.005;
  int64_t actor_update_frequency = 1;
  int64_t critic_target_update_frequency = 2;
  int64_t batch_size = 512;
  double log_std_min = -5, log_std_max = 2;
  SacGradientsKind gradients = SacGradientsKind::Derived;
};

// Twin Q networks evaluated as one batched MLP ([2, B, ...] through grouped_linear): half the kernel
// launches of two separate nets, the same arithmetic.
struct TwinCriticImpl : torch::nn::Module {
  TwinCriticImpl(int64_t obs_dim, int64_t action_dim, int64_t hidden, int64_t layers);
  torch::Tensor forward(const torch::Tensor& obs, const torch::Tensor& action);  // [2, B, 1]
  std::vector<torch::Tensor> weights, biases;
};
TORCH_MODULE(TwinCritic);

struct ActorImpl : torch::nn::Module {
  ActorImpl(int64_t obs_dim, int64_t action_dim, int64_t hidden, int64_t layers, double log_std_min,
            double log_std_max);
  // Mean and std of the pre-tanh Gaussian.
  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& obs);
  // An nn::Linear's weight [out, in] and bias [out] (or tensors shaped like them, such as their
  // gradients) as a one-net grouped layer: w [1, in, out], b [1, 1, out], views without copies.
  static std::pair<torch::Tensor, torch::Tensor> as_group(const torch::Tensor& weight, const torch::Tensor& bias);
  torch::nn::Sequential trunk{nullptr};
  double log_std_min, log_std_max;
};
TORCH_MODULE(Actor);

// target <- (1 - tau) target + tau source, and target <- source (SAC's and IQL's target nets).
void soft_update(TwinCritic& target, const TwinCritic& source, double tau);
void copy_params(TwinCritic& target, const TwinCritic& source);

struct SacStats {
  double critic_loss = 0, actor_loss = 0, alpha = 0, entropy = 0, batch_reward = 0;
};

class SacLosses;

class SacAgent {
 public:
  SacAgent(int64_t obs_dim, int64_t action_dim, const SacSettings& settings, uint64_t seed);
  ~SacAgent();

  // One action in [-1, 1]^A: sampled (exploration) or the mean (evaluation).
  void act(const float* obs, float* action, bool sample);

  // One gradient step on a batch from `buffer` (critic; actor and temperature every
  // actor_update_frequency; target every critic_target_update_frequency).
  SacStats update(ReplayBuffer& buffer, int64_t step);
  // PEBBLE: the same, with the reward replaced by the normalised k-NN state entropy of obs
  // against every stored observation.
  SacStats update_state_entropy(ReplayBuffer& buffer, int64_t step, int64_t k = 5);

  // PEBBLE resets the critic (and its optimiser) after unsupervised pre-training.
  void reset_critic();

  double alpha() const;
  const SacSettings& settings() const { return settings_; }
  void save(torch::serialize::OutputArchive& archive) const;
  void load(torch::serialize::InputArchive& archive);
  std::mt19937_64& rng() { return rng_; }

  // The networks and the temperature, as the update reads and writes them (tests compare the
  // hand-derived gradients with autograd on these).
  Actor& actor() { return actor_; }
  TwinCritic& critic() { return critic_; }
  TwinCritic& critic_target() { return critic_target_; }
  const torch::Tensor& log_alpha() const { return log_alpha_; }

 private:
  SacStats update_from(const TransitionBatch& batch, const torch::Tensor& reward, int64_t step);
  int64_t obs_dim_, action_dim_;
  SacSettings settings_;
  Actor actor_{nullptr};
  TwinCritic critic_{nullptr}, critic_target_{nullptr};
  torch::Tensor log_alpha_;
  std::unique_ptr<torch::optim::Adam> actor_opt_, critic_opt_, alpha_opt_;
  std::mt19937_64 rng_;
  RunningStd entropy_stats_;
  std::vector<float> act_scratch_[2];  // act()'s layer outputs, reused
  std::unique_ptr<SacLosses> gradients_;  // the update's losses and gradients (sac_gradients.h)
};

}  // namespace erlvlm::rl
