#pragma once
// The replay buffer of off-policy RL, preallocated once (no allocation per step), with
// relabelling of every stored reward when the reward model changes.
#include <torch/torch.h>

#include <functional>
#include <random>

namespace erlvlm::rl {

struct TransitionBatch {
  torch::Tensor obs, action, reward, next_obs, not_done, not_done_no_max;  // [B, ...]; reward [B,1]
  torch::Tensor index;                                                      // [B] int64 slots
};

class ReplayBuffer {
 public:
  ReplayBuffer(int64_t capacity, int64_t obs_dim, int64_t action_dim);

  // `done`: the episode ended; `done_no_max`: it ended by termination, not by the time limit
  // (bootstrapping continues through a time-limit end, as in PEBBLE).
  void add(const float* obs, const float* action, float reward, const float* next_obs, bool done,
           bool done_no_max);

  // A transition whose reward is not known yet (learned rewards are computed for several steps
  // at once): stored, but not sampled until set_pending_rewards gives it its reward. Pending
  // transitions are always the newest; add() is refused while any is pending.
  void add_pending(const float* obs, const float* action, const float* next_obs, bool done, bool done_no_max);
  // The rewards of the `n` pending transitions, oldest first (n must equal pending()).
  void set_pending_rewards(const float* rewards, int64_t n);
  int64_t pending() const { return pending_; }

  int64_t size() const { return full_ ? capacity_ : next_; }
  int64_t capacity() const { return capacity_; }
  bool full() const { return full_; }
  // Slot of the most recent transition's successor (where the next add goes).
  int64_t next_slot() const { return next_; }

  // Uniform sample of `batch` transitions (with replacement) among those with a reward (all but
  // the pending ones), into reused tensors.
  const TransitionBatch& sample(int64_t batch, std::mt19937_64& rng);

  // Replaces the reward of every stored transition, `batch` slots at a time:
  // rewards[i] = reward_of(slot indices)[i]. Covers the whole buffer also after it has
  // wrapped (PEBBLE's relabel_with_predictor stops at the write index once full); pending
  // transitions get their reward too and stop being pending.
  void relabel(const std::function<torch::Tensor(const torch::Tensor& slots)>& reward_of,
               int64_t batch = 4096);

  // The stored observations [size, obs_dim] (a view, no copy): PEBBLE's k-NN reference set.
  torch::Tensor observations() const { return obs_.slice(0, 0, size()); }
  torch::Tensor rewards() const { return reward_.slice(0, 0, size()); }
  const torch::Tensor& all_obs() const { return obs_; }
  const torch::Tensor& all_next_obs() const { return next_obs_; }
  const torch::Tensor& all_actions() const { return action_; }

  // Bytes held by the preallocated storage.
  int64_t bytes() const;

  void save(torch::serialize::OutputArchive& archive) const;
  void load(torch::serialize::InputArchive& archive);

 private:
  void write(const float* obs, const float* action, float reward, const float* next_obs, bool done, bool done_no_max);
  int64_t capacity_, obs_dim_, action_dim_;
  int64_t next_ = 0, pending_ = 0;
  bool full_ = false;
  torch::Tensor obs_, action_, reward_, next_obs_, not_done_, not_done_no_max_;
  TransitionBatch batch_;
  std::vector<int64_t> index_scratch_;
};

}  // namespace erlvlm::rl
