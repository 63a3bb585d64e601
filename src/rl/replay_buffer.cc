#include "erlvlm/rl/replay_buffer.h"

#include <cstring>

#include "erlvlm/core/error.h"

namespace erlvlm::rl {

ReplayBuffer::ReplayBuffer(int64_t capacity, int64_t obs_dim, int64_t action_dim)
    : capacity_(capacity), obs_dim_(obs_dim), action_dim_(action_dim) {
  if (capacity < 1) throw Error("replay buffer capacity must be >= 1");
  auto f = torch::kFloat32;
  obs_ = torch::zeros({capacity, obs_dim}, f);
  next_obs_ = torch::zeros({capacity, obs_dim}, f);
  action_ = torch::zeros({capacity, action_dim}, f);
  reward_ = torch::zeros({capacity, 1}, f);
  not_done_ = torch::zeros({capacity, 1}, f);
  not_done_no_max_ = torch::zeros({capacity, 1}, f);
}

void ReplayBuffer::add(const float* obs, const float* action, float reward, const float* next_obs,
                       bool done, bool done_no_max) {
  if (pending_ > 0) throw Error("internal: replay buffer add() while transitions wait for their rewards");
  write(obs, action, reward, next_obs, done, done_no_max);
}

void ReplayBuffer::add_pending(const float* obs, const float* action, const float* next_obs, bool done,
                               bool done_no_max) {
  if (pending_ >= capacity_) throw Error("internal: replay buffer full of transitions without rewards");
  write(obs, action, 0.f, next_obs, done, done_no_max);
  ++pending_;
}

void ReplayBuffer::write(const float* obs, const float* action, float reward, const float* next_obs, bool done,
                         bool done_no_max) {
  const int64_t i = next_;
  std::memcpy(obs_.data_ptr<float>() + i * obs_dim_, obs, sizeof(float) * obs_dim_);
  std::memcpy(next_obs_.data_ptr<float>() + i * obs_dim_, next_obs, sizeof(float) * obs_dim_);
  std::memcpy(action_.data_ptr<float>() + i * action_dim_, action, sizeof(float) * action_dim_);
  reward_.data_ptr<float>()[i] = reward;
  not_done_.data_ptr<float>()[i] = done ? 0.f : 1.f;
  not_done_no_max_.data_ptr<float>()[i] = done_no_max ? 0.f : 1.f;
  next_ = (next_ + 1) % capacity_;
  if (next_ == 0) full_ = true;
}

void ReplayBuffer::set_pending_rewards(const float* rewards, int64_t n) {
  if (n != pending_)
    throw Error("internal: " + std::to_string(n) + " rewards for " + std::to_string(pending_) + " pending transitions");
  float* r = reward_.data_ptr<float>();
  for (int64_t k = 0; k < n; ++k) r[(next_ - n + k + capacity_) % capacity_] = rewards[k];
  pending_ = 0;
}

const TransitionBatch& ReplayBuffer::sample(int64_t batch, std::mt19937_64& rng) {
  const int64_t sampleable = size() - pending_;
  if (sampleable <= 0) throw Error("sampling from a replay buffer with no rewarded transition");
  index_scratch_.resize(batch);
  std::uniform_int_distribution<int64_t> pick(0, sampleable - 1);
  for (auto& i : index_scratch_) i = pick(rng);
  // Once wrapped, the pending (newest) slots sit just before next_: count from the oldest.
  if (full_ && pending_ > 0)
    for (auto& i : index_scratch_) i = (next_ + i) % capacity_;
  if (!batch_.index.defined() || batch_.index.size(0) != batch) {
    batch_.index = torch::empty({batch}, torch::kInt64);
    batch_.obs = torch::empty({batch, obs_dim_});
    batch_.next_obs = torch::empty({batch, obs_dim_});
    batch_.action = torch::empty({batch, action_dim_});
    batch_.reward = torch::empty({batch, 1});
    batch_.not_done = torch::empty({batch, 1});
    batch_.not_done_no_max = torch::empty({batch, 1});
  }
  std::memcpy(batch_.index.data_ptr<int64_t>(), index_scratch_.data(), sizeof(int64_t) * batch);
  torch::index_select_out(batch_.obs, obs_, 0, batch_.index);
  torch::index_select_out(batch_.next_obs, next_obs_, 0, batch_.index);
  torch::index_select_out(batch_.action, action_, 0, batch_.index);
  torch::index_select_out(batch_.reward, reward_, 0, batch_.index);
  torch::index_select_out(batch_.not_done, not_done_, 0, batch_.index);
  torch::index_select_out(batch_.not_done_no_max, not_done_no_max_, 0, batch_.index);
  return batch_;
}

void ReplayBuffer::relabel(const std::function<torch::Tensor(const torch::Tensor&)>& reward_of,
                           int64_t batch) {
  const int64_t n = size();
  for (int64_t start = 0; start < n; start += batch) {
    const int64_t end = std::min(n, start + batch);
    auto slots = torch::arange(start, end, torch::kInt64);
    auto r = reward_of(slots).reshape({end - start, 1});
    reward_.slice(0, start, end).copy_(r);
  }
  pending_ = 0;
}

int64_t ReplayBuffer::bytes() const {
  return (obs_.numel() + next_obs_.numel() + action_.numel() + reward_.numel() + not_done_.numel() +
          not_done_no_max_.numel()) * static_cast<int64_t>(sizeof(float));
}

void ReplayBuffer::save(torch::serialize::OutputArchive& a) const {
  if (pending_ > 0) throw Error("internal: checkpoint of a replay buffer with transitions still without rewards");
  a.write("obs", obs_);
  a.write("next_obs", next_obs_);
  a.write("action", action_);
  a.write("reward", reward_);
  a.write("not_done", not_done_);
  a.write("not_done_no_max", not_done_no_max_);
  a.write("cursor", torch::tensor({next_, static_cast<int64_t>(full_)}, torch::kInt64));
}

void ReplayBuffer::load(torch::serialize::InputArchive& a) {
  torch::Tensor cursor;
  for (auto [name, t] : {std::pair{"obs", &obs_}, {"next_obs", &next_obs_}, {"action", &action_},
                         {"reward", &reward_}, {"not_done", &not_done_},
                         {"not_done_no_max", &not_done_no_max_}}) {
    torch::Tensor loaded;
    a.read(name, loaded);
    if (loaded.sizes() != t->sizes()) throw Error(std::string("replay buffer checkpoint: '") + name + "' has another shape");
    t->copy_(loaded);
  }
  a.read("cursor", cursor);
  next_ = cursor[0].item<int64_t>();
  full_ = cursor[1].item<int64_t>() != 0;
  pending_ = 0;
}

}  // namespace erlvlm::rl
