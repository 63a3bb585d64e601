#pragma once
// The rewards the replay buffer's transitions carry: the task's own (env-reward), 0 (none), the
// learned reward (or CLIP's score, clip-score) of each step's frame, or RoboCLIP's score of each
// episode at its last step (roboclip). New steps' frames wait in a batch (the buffer holds their
// transitions pending, unsampled) and are rewarded together; after each fit the whole buffer is
// relabelled. reward_normalize (settings.h: RewardScale) sets an affine map at each relabelling
// that new steps get too.
#include <torch/torch.h>

#include <optional>

#include "erlvlm/train/checkpoint_state.h"
#include "erlvlm/reward/ensemble.h"
#include "erlvlm/rl/replay_buffer.h"
#include "erlvlm/similarity/similarity_model.h"
#include "settings.h"
#include "step_store.h"

namespace erlvlm::train {

class StepRewards {
 public:
  // `ensemble` is null but for a learned reward; `similarity` is the model of clip-score and roboclip.
  StepRewards(const LoopSettings& settings, int64_t capacity, reward::RewardEnsemble* ensemble,
              similarity::SimilarityModel* similarity = nullptr);

  // Where the next step's frame goes (CHW uint8), until reward_pending() rewards it.
  uint8_t* next_pending_frame(const rl::ReplayBuffer& buffer);
  bool batch_full(const rl::ReplayBuffer& buffer) const { return buffer.pending() == batch_; }
  // Rewards the pending steps, hands them to the buffer, and returns the sum of their rewards.
  double reward_pending(rl::ReplayBuffer& buffer);
  // Every stored transition's reward anew, from `store` (frames or true rewards). `rated_span`:
  // the model's mean reward on the lowest and the highest rated class (Feedback::rated_reward_span),
  // which reward_normalize=rated maps to 0 and 1; without it (one class rated) the map stays.
  void relabel(rl::ReplayBuffer& buffer, StepStore& store,
               const std::optional<std::pair<double, double>>& rated_span = std::nullopt);
  // The learned reward of one CHW frame (with the normalisation's map not applied: evaluation
  // and the expert curve report the model's own scale).
  float model_reward(const uint8_t* chw) const;

  // roboclip: where the episode's next frame goes (CHW uint8); end_episode() scores the frames
  // kept since the last call (the reward of the episode's last step) and forgets them.
  uint8_t* next_episode_frame();
  float end_episode();

  std::vector<StateField> checkpoint_fields();

 private:
  // Frames per inference batch: the ensemble's batch inference costs a fraction of batch-1's per
  // frame (bench_train); until then the steps are not sampled, at most this many of the newest.
  static constexpr int64_t kBatch = 100;
  // The frame model's rewards of uint8 frames (the ensemble's or CLIP's score), before the map.
  torch::Tensor raw_rewards(const torch::Tensor& frames, int64_t batch) const;

  const LoopSettings& settings_;
  reward::RewardEnsemble* ensemble_;
  similarity::SimilarityModel* similarity_;
  std::vector<uint8_t> episode_frames_;  // roboclip: the episode's frames so far
  int64_t episode_length_ = 0;
  int64_t batch_ = 1;
  torch::Tensor pending_frames_;  // [batch_, 3, S, S] uint8
  double shift_ = 0, scale_ = 1;  // r = (raw - shift) * scale
};

}  // namespace erlvlm::train
