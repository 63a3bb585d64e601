#pragma once
// The rewards the replay buffer's transitions carry: the task's own (env-reward), 0 (none) or the
// learned reward of each step's frame. New steps' frames wait in a batch (the buffer holds their
// transitions pending, unsampled) and are rewarded together; after each fit the whole buffer is
// relabelled. With reward_normalize the learned reward is standardised over the buffer at each
// relabelling and new steps get the same affine map.
#include <torch/torch.h>

#include "erlvlm/train/checkpoint_state.h"
#include "erlvlm/reward/ensemble.h"
#include "erlvlm/rl/replay_buffer.h"
#include "settings.h"
#include "step_store.h"

namespace erlvlm::train {

class StepRewards {
 public:
  // `ensemble` is null for env-reward and none.
  StepRewards(const LoopSettings& settings, int64_t capacity, reward::RewardEnsemble* ensemble);

  // Where the next step's frame goes (CHW uint8), until reward_pending() rewards it.
  uint8_t* next_pending_frame(const rl::ReplayBuffer& buffer);
  bool batch_full(const rl::ReplayBuffer& buffer) const { return buffer.pending() == batch_; }
  // Rewards the pending steps, hands them to the buffer, and returns the sum of their rewards.
  double reward_pending(rl::ReplayBuffer& buffer);
  // Every stored transition's reward anew, from `store` (frames or true rewards).
  void relabel(rl::ReplayBuffer& buffer, StepStore& store);
  // The learned reward of one CHW frame (with the normalisation's map not applied: evaluation
  // and the expert curve report the model's own scale).
  float model_reward(const uint8_t* chw) const;

  std::vector<StateField> checkpoint_fields();

 private:
  // Frames per inference batch: the ensemble's batch inference costs a fraction of batch-1's per
  // frame (bench_train); until then the steps are not sampled, at most this many of the newest.
  static constexpr int64_t kBatch = 100;
  const LoopSettings& settings_;
  reward::RewardEnsemble* ensemble_;
  int64_t batch_ = 1;
  torch::Tensor pending_frames_;  // [batch_, 3, S, S] uint8
  double shift_ = 0, scale_ = 1;  // r = (raw - shift) * scale
};

}  // namespace erlvlm::train
