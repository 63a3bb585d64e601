#pragma once
// SAC's losses as the textbook (and CleanRL, PEBBLE) write them, through autograd: the readable
// twin of the hand-derived SacGradients, selected with `sac.gradients=autograd`. Both draw the
// same noise from torch's generator and agree to float rounding (tests/rl/sac_gradients_test.cc);
// this one is slower (bench_rl's BM_SacUpdate).
#include <torch/torch.h>

#include <vector>

#include "erlvlm/rl/sac_gradients.h"

namespace erlvlm::rl {

// a ~ pi(.|obs) reparameterised, tanh-squashed; `log_prob` [B, 1] of the squashed action.
torch::Tensor sample_action(Actor& actor, const torch::Tensor& obs, torch::Tensor* log_prob);

class AutogradSacLosses : public SacLosses {
 public:
  double critic_loss(Actor& actor, TwinCritic& critic, TwinCritic& target, const TransitionBatch& batch,
                     const torch::Tensor& reward, double alpha, double discount) override;
  ActorLoss actor_loss(Actor& actor, TwinCritic& critic, const torch::Tensor& obs, double alpha) override;
  const std::vector<torch::Tensor>& critic_grads() const override { return critic_grads_; }
  const std::vector<torch::Tensor>& actor_grads() const override { return actor_grads_; }

 private:
  std::vector<torch::Tensor> critic_grads_, actor_grads_;
};

}  // namespace erlvlm::rl
