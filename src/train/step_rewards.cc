#include "step_rewards.h"

#include <algorithm>

#include "erlvlm/core/error.h"

namespace erlvlm::train {

StepRewards::StepRewards(const LoopSettings& settings, int64_t capacity, reward::RewardEnsemble* ensemble,
                         similarity::SimilarityModel* similarity)
    : settings_(settings), ensemble_(ensemble), similarity_(similarity) {
  if (!settings_.frame_reward()) return;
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
  auto raw = raw_rewards(pending_frames_.slice(0, 0, n), batch_);
  auto r = ((raw.to(torch::kFloat64) - shift_) * scale_).to(torch::kFloat32).contiguous();
  buffer.set_pending_rewards(r.data_ptr<float>(), n);
  return r.sum().item<double>();
}

float StepRewards::model_reward(const uint8_t* chw) const {
  const int64_t S = settings_.image_size;
  auto t = torch::from_blob(const_cast<uint8_t*>(chw), {1, 3, S, S}, torch::kUInt8);
  return raw_rewards(t, 1).item<float>();
}

torch::Tensor StepRewards::raw_rewards(const torch::Tensor& frames, int64_t batch) const {
  return ensemble_ ? ensemble_->mean_rewards(frames, batch) : similarity_->frame_scores(frames, batch);
}

uint8_t* StepRewards::next_episode_frame() {
  const int64_t S = settings_.image_size, bytes = 3 * S * S;
  episode_frames_.resize((episode_length_ + 1) * bytes);
  return episode_frames_.data() + episode_length_++ * bytes;
}

float StepRewards::end_episode() {
  const int64_t S = settings_.image_size;
  const auto frames = torch::from_blob(episode_frames_.data(), {episode_length_, 3, S, S}, torch::kUInt8);
  const float score = similarity_->episode_score(frames);
  episode_length_ = 0;  // the vector keeps its memory for the next episode
  return score;
}

void StepRewards::relabel(rl::ReplayBuffer& buffer, StepStore& store,
                          const std::optional<std::pair<double, double>>& rated_span) {
  const int64_t batch = settings_.reward_infer_batch;
  if (!settings_.frame_reward()) {
    // method=none: every reward is 0 from the start, nothing to relabel; roboclip's episode
    // scores never change.
    if (settings_.task_reward()) buffer.relabel([&](const torch::Tensor& slots) { return store.true_rewards(slots); }, batch);
    return;
  }
  // A similarity score never changes: only a map over the buffer (reward_normalize) needs it again.
  if (similarity_ && settings_.reward_scale == RewardScale::Raw) return;
  buffer.relabel([&](const torch::Tensor& slots) { return raw_rewards(store.frames(slots), batch); }, batch);
  auto r = buffer.rewards();  // a view: mapped in place
  if (settings_.reward_scale == RewardScale::Buffer && buffer.size() > 1) {
    shift_ = r.mean().item<double>();
    scale_ = 1.0 / std::max(r.std().item<double>(), 1e-6);
  } else if (settings_.reward_scale == RewardScale::Rated && rated_span) {
    const auto [low, high] = *rated_span;
    // A model that ranks the classes the wrong way round (or not at all) yet keeps the last map.
    if (high - low > 1e-6) shift_ = low, scale_ = 1.0 / (high - low);
  }
  if (settings_.reward_scale != RewardScale::Raw) r.sub_(shift_).mul_(scale_);
}

std::vector<StateField> StepRewards::checkpoint_fields() { return {array_field("reward_norm", true, shift_, scale_)}; }

}  // namespace erlvlm::train
