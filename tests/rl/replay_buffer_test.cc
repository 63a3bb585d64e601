#include "erlvlm/rl/replay_buffer.h"

#include <gtest/gtest.h>

#include <set>

#include "erlvlm/core/error.h"

namespace erlvlm::rl {
namespace {

void fill(ReplayBuffer& buf, int n, int offset = 0) {
  for (int i = 0; i < n; ++i) {
    float obs[2] = {static_cast<float>(i + offset), 1.f};
    float next[2] = {static_cast<float>(i + offset + 1), 1.f};
    float act[1] = {0.5f};
    buf.add(obs, act, -1.f, next, false, false);
  }
}

TEST(ReplayBuffer, RelabelChangesEveryStoredRewardToThePrediction) {
  ReplayBuffer buf(1000, 2, 1);
  fill(buf, 700);
  // The "reward model": 2 x the first observation coordinate.
  buf.relabel([&](const torch::Tensor& slots) { return buf.all_obs().index_select(0, slots).select(1, 0) * 2; }, 64);
  auto r = buf.rewards().squeeze(1);
  auto expected = buf.observations().select(1, 0) * 2;
  EXPECT_EQ(r.size(0), 700);
  EXPECT_TRUE(torch::equal(r, expected));
}

TEST(ReplayBuffer, RelabelCoversTheWholeBufferAfterWrapping) {
  ReplayBuffer buf(100, 2, 1);
  fill(buf, 250);
  EXPECT_TRUE(buf.full());
  EXPECT_EQ(buf.size(), 100);
  EXPECT_EQ(buf.next_slot(), 50);
  int64_t seen = 0;
  buf.relabel([&](const torch::Tensor& slots) {
    seen += slots.size(0);
    return torch::full({slots.size(0)}, 3.0f);
  }, 30);
  EXPECT_EQ(seen, 100);
  EXPECT_TRUE(torch::all(buf.rewards() == 3.0f).item<bool>());
  // The oldest surviving transition is 150 (slot 50), the newest 249 (slot 49).
  EXPECT_EQ(buf.all_obs()[50][0].item<float>(), 150.f);
  EXPECT_EQ(buf.all_obs()[49][0].item<float>(), 249.f);
}

TEST(ReplayBuffer, SampleReturnsStoredTransitions) {
  ReplayBuffer buf(50, 2, 1);
  fill(buf, 20);
  std::mt19937_64 rng(1);
  const auto& b = buf.sample(32, rng);
  EXPECT_EQ(b.obs.size(0), 32);
  for (int i = 0; i < 32; ++i) {
    EXPECT_LT(b.obs[i][0].item<float>(), 20.f);
    EXPECT_EQ(b.next_obs[i][0].item<float>(), b.obs[i][0].item<float>() + 1);
  }
}

// Transitions waiting for their learned reward are never sampled, before and after the buffer
// has wrapped, and take their rewards in order once given.
TEST(ReplayBuffer, PendingTransitionsAreNotSampledUntilTheyHaveRewards) {
  for (const int stored : {20, 87}) {  // 87 into 40 slots: wrapped, the pending ones straddle slot 0
    ReplayBuffer buf(40, 2, 1);
    fill(buf, stored - 5);
    for (int i = stored - 5; i < stored; ++i) {
      float obs[2] = {static_cast<float>(i), 1.f}, next[2] = {static_cast<float>(i + 1), 1.f}, act[1] = {0.5f};
      buf.add_pending(obs, act, next, false, false);
    }
    EXPECT_EQ(buf.pending(), 5);
    std::mt19937_64 rng(3);
    std::set<float> drawn;
    for (int k = 0; k < 50; ++k) {
      const auto& b = buf.sample(64, rng);
      for (int i = 0; i < 64; ++i) drawn.insert(b.obs[i][0].item<float>());
    }
    const int oldest = std::max(0, stored - 40);
    EXPECT_EQ(static_cast<int>(drawn.size()), stored - 5 - oldest) << stored;  // every rewarded one, no other
    EXPECT_EQ(*drawn.begin(), static_cast<float>(oldest));
    EXPECT_EQ(*drawn.rbegin(), static_cast<float>(stored - 6));
    float obs[2] = {0, 0}, act[1] = {0};
    EXPECT_THROW(buf.add(obs, act, 0.f, obs, false, false), Error);  // pending ones stay the newest
    EXPECT_THROW(buf.set_pending_rewards(std::vector<float>(4).data(), 4), Error);

    const std::vector<float> rewards{10, 11, 12, 13, 14};
    buf.set_pending_rewards(rewards.data(), 5);
    EXPECT_EQ(buf.pending(), 0);
    const auto all = buf.all_obs().select(1, 0);
    for (int64_t slot = 0; slot < buf.size(); ++slot) {
      const float step = all[slot].item<float>(), r = buf.rewards()[slot][0].item<float>();
      EXPECT_EQ(r, step >= stored - 5 ? 10 + (step - (stored - 5)) : -1.f) << "slot " << slot;
    }
    for (int k = 0; k < 50 && drawn.size() < static_cast<size_t>(stored - oldest); ++k) {
      const auto& b = buf.sample(64, rng);
      for (int i = 0; i < 64; ++i) drawn.insert(b.obs[i][0].item<float>());
    }
    EXPECT_EQ(static_cast<int>(drawn.size()), stored - oldest);  // now sampled too
  }
}

TEST(ReplayBuffer, SaveLoadRestoresContentsAndCursor) {
  ReplayBuffer buf(30, 2, 1);
  fill(buf, 45);
  torch::serialize::OutputArchive out;
  buf.save(out);
  std::stringstream ss;
  out.save_to(ss);
  ReplayBuffer back(30, 2, 1);
  torch::serialize::InputArchive in;
  in.load_from(ss);
  back.load(in);
  EXPECT_EQ(back.size(), 30);
  EXPECT_EQ(back.next_slot(), 15);
  EXPECT_TRUE(torch::equal(back.all_obs(), buf.all_obs()));
}

}  // namespace
}  // namespace erlvlm::rl
