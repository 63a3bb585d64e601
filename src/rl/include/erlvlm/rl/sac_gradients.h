#pragma once
// SAC's two losses and their parameter gradients, derived by hand and computed on reused
// buffers, and a fused Adam step.
//
// Why: through autograd one SAC update at the paper's sizes issued ~2,000 tensor operations
// (views, scalar wrappers, per-parameter Adam ops), and those took more time than its matrix
// products (docs/PERFORMANCE.md). Here the same arithmetic is a fixed sequence of sgemm calls
// (rl/dense.h) and a few fused loops; the
// results agree with autograd's to float rounding (tests/rl/sac_gradients_test.cc, which keeps
// the autograd formulation as the reference).
//
// The networks' own modules (Actor, TwinCritic) hold the parameters and still serve act()
// and checkpoints; this reads their parameters and writes gradient buffers shaped like them.
#include <torch/torch.h>

#include <vector>

#include "erlvlm/rl/sac.h"

namespace erlvlm::rl {

// SAC's two losses and their gradients with respect to the networks' parameters: the update
// (SacAgent::update_from) takes its Adam steps from these. Two implementations compute the
// same arithmetic: SacGradients (by hand, fast) and AutogradSacLosses (sac_autograd.h, the
// textbook formulation through autograd; `sac.gradients=autograd`).
class SacLosses {
 public:
  struct ActorLoss {
    double loss = 0;           // mean(alpha log pi(a|s) - min Q(s, a))
    double mean_log_prob = 0;  // mean log pi(a|s): the temperature's gradient needs it
  };
  virtual ~SacLosses() = default;
  // Critic: with a' ~ pi(s') (noise from torch's generator, as torch::randn draws it),
  // y = reward + not_done * discount * (min Q_target(s', a') - alpha log pi(a'|s')), and the
  // loss sum over both Q nets of mean (Q(s, a) - y)^2. Its gradients go to critic_grads(),
  // in critic->parameters() order. Returns the loss.
  virtual double critic_loss(Actor& actor, TwinCritic& critic, TwinCritic& target, const TransitionBatch& batch,
                             const torch::Tensor& reward, double alpha, double discount) = 0;
  // Actor: a ~ pi(s) reparameterised (torch's generator), loss mean(alpha log pi(a|s) -
  // min(Q1, Q2)(s, a)); its gradients go to actor_grads() in actor->parameters() order. The
  // critic's weights get none: the gradient flows through its input only.
  virtual ActorLoss actor_loss(Actor& actor, TwinCritic& critic, const torch::Tensor& obs, double alpha) = 0;
  virtual const std::vector<torch::Tensor>& critic_grads() const = 0;
  virtual const std::vector<torch::Tensor>& actor_grads() const = 0;
};

class SacGradients : public SacLosses {
 public:
  double critic_loss(Actor& actor, TwinCritic& critic, TwinCritic& target, const TransitionBatch& batch,
                     const torch::Tensor& reward, double alpha, double discount) override;
  ActorLoss actor_loss(Actor& actor, TwinCritic& critic, const torch::Tensor& obs, double alpha) override;
  const std::vector<torch::Tensor>& critic_grads() const override { return critic_grads_; }
  const std::vector<torch::Tensor>& actor_grads() const override { return actor_grads_; }

  // The buffers an MLP pass keeps: its input and every layer's output, [G, B, out]
  // (post-ReLU for hidden layers).
  struct Pass {
    torch::Tensor input;               // [B, in], shared by the G nets
    std::vector<torch::Tensor> outputs;
  };

 private:
  // Scratch, reallocated only when the batch size or a layer's shape changes.
  torch::Tensor buffer(size_t slot, at::IntArrayRef sizes);
  void sample_policy(Actor& actor, const torch::Tensor& obs, Pass& pass);

  std::vector<torch::Tensor> scratch_;
  std::vector<torch::Tensor> critic_grads_, actor_grads_;
  Pass actor_pass_, critic_pass_;
  // Per sample of the last policy draw: noise, action, log pi, tanh of the log-std head, std.
  torch::Tensor noise_, action_, log_prob_, tanh_s_, std_;
};

// One Adam step (torch::optim::Adam's arithmetic, its options and its per-parameter state, so
// saved optimisers load either way) with `grads[i]` the gradient of the optimiser's i-th
// parameter, in one pass over each parameter. Weight decay and amsgrad are not supported.
void adam_step(torch::optim::Adam& optimizer, const std::vector<torch::Tensor>& grads);

}  // namespace erlvlm::rl
