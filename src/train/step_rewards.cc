#include "step_rewards.h"

#include <algorithm>

#include "erlvlm/core/error.h"

namespace erlvlm::train {

StepRewards::StepRewards(const LoopSettings& settings, int64_t capacity, reward::RewardEnsemble* ensemble)
    : settings_(settings), ensemble_(ensemble) {
  if (!ensemble_) return;
  // A buffer under 2 * kBatch slots (short test runs) waits for half its size at most.
  batch_ = std::clamp<int64_t>(capacity / 2, 1, kBatch);
  const int64_t S = settings_.image_size;
  pending_frames_ = torch::zeros({batch_, 3, S, S}, torch::kUInt8);
}

uint8_t* StepRewards::next_pending_frame(const rl::ReplayBuffer& buffer) {
  const int64_t n = buffer.pending();
  if (n >= batch_) throw Error("internal: step frames pending beyond their batch");
  return pending_frames_.data_ptr<uint8_t>() + n * pending_frames_[0].numel();
}

double StepRewards::reward_pending(rl::ReplayBuffer& buffer) {
  const int64_t n = buffer.pending();
  if (n == 0) return 0;
  auto raw = ensemble_->mean_rewards(pending_frames_.slice(0, 0, n), batch_);
  auto r = ((raw.to(torch::kFloat64) - shift_) * scale_).to(torch::kFloat32).contiguous();
  buffer.set_pending_rewards(r.data_ptr<float>(), n);
  return r.sum().item<double>();
}

float StepRewards::model_reward(const uint8_t* chw) const {
  const int64_t S = settings_.image_size;
  auto t = torch::from_blob(const_cast<uint8_t*>(chw), {1, 3, S, S}, torch::kUInt8);
  return ensemble_->mean_rewards(t).item<float>();
}

void StepRewards::relabel(rl::ReplayBuffer& buffer, StepStore& store) {
  const int64_t batch = settings_.reward_infer_batch;
  if (!ensemble_) {
    // method=none: every reward is 0 from the start, nothing to relabel.
    if (settings_.task_reward()) buffer.relabel([&](const torch::Tensor& slots) { return store.true_rewards(slots); }, batch);
    return;
  }
  buffer.relabel([&](const torch::Tensor& slots) { return ensemble_->mean_rewards(store.frames(slots), batch); }, batch);
  if (settings_.reward_normalize && buffer.size() > 1) {
    auto r = buffer.rewards();  // a view: normalised in place
    shift_ = r.mean().item<double>();
    scale_ = 1.0 / std::max(r.std().item<double>(), 1e-6);
    r.sub_(shift_).mul_(scale_);
  }
}

std::vector<StateField> StepRewards::checkpoint_fields() { return {array_field("reward_norm", true, shift_, scale_)}; }

}  // namespace erlvlm::train
