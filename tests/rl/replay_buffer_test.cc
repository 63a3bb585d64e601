#include "erlvlm/rl/replay_buffer.h"

#include <gtest/gtest.h>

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
