// The training loop's parts on their own: typed settings and the schedule, the query pool, a
// checkpoint's state fields, the CSV tables, the step store, the learned reward's scale.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <set>
#include <sstream>

#include "../common/error_of.h"
#include "../common/scratch_dir.h"
#include "erlvlm/train/checkpoint_state.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/train/train.h"
#include "erlvlm/env/env.h"
#include "feedback.h"
#include "erlvlm/train/metrics_table.h"
#include "settings.h"
#include "step_rewards.h"
#include "step_store.h"

namespace erlvlm::train {
namespace {
namespace fs = std::filesystem;
using erlvlm::testing::error_of;

TEST(LoopSettings, AreTheConfigsValuesTyped) {
  const Config c = resolve_train_config({}, {"method=rl-vlm-f", "num_seed_steps=7", "num_unsup_steps=3",
                                             "num_interact=11", "max_feedback=40", "sac.alpha_lr=0.002",
                                             "query_pool_episodes=9", "store_frames=false", "image_size=71"});
  const LoopSettings s = loop_settings_from(c);
  EXPECT_EQ(s.method, Method::RlVlmF);
  EXPECT_TRUE(s.preferences());
  EXPECT_TRUE(s.learned_reward());
  EXPECT_EQ(s.schedule.first_feedback_step(), 10);
  EXPECT_EQ(s.schedule.num_interact, 11);
  EXPECT_EQ(s.query_pool_episodes, 9);
  EXPECT_FALSE(s.store_frames);
  EXPECT_EQ(s.image_size, 71);
  EXPECT_DOUBLE_EQ(s.sac.alpha_lr, 0.002);
  EXPECT_FALSE(loop_settings_from(resolve_train_config({}, {"method=env-reward"})).learned_reward());
}

// The authors' defaults (PEBBLE's sac.yaml, ERL-VLM's query pool) unless a preset says otherwise.
TEST(LoopSettings, DefaultsAreTheAuthors) {
  const LoopSettings s = loop_settings_from(resolve_train_config({}, {}));
  EXPECT_DOUBLE_EQ(s.sac.lr, 3e-4);
  EXPECT_DOUBLE_EQ(s.sac.alpha_lr, 1e-4);
  EXPECT_EQ(s.sac.critic_target_update_frequency, 2);
  EXPECT_EQ(s.query_pool_episodes, 100);
}

TEST(Schedule, FeedbackComesAtTheFirstStepThenEveryKWhileBudgetLasts) {
  Schedule k;
  k.num_seed_steps = 100, k.num_unsup_steps = 50, k.num_interact = 20, k.reward_batch = 8, k.max_feedback = 20;
  std::vector<int64_t> steps;
  for (int64_t step = 0; step < 260; ++step)
    if (k.is_feedback_step(step, true, step < 190 ? 0 : 20)) steps.push_back(step);
  EXPECT_EQ(steps, (std::vector<int64_t>{150, 170}));  // from 190 on the budget is spent
  EXPECT_TRUE(k.is_feedback_step(150, false, 0));   // env-reward relabels at the first
  EXPECT_FALSE(k.is_feedback_step(170, false, 0));  // and never again
  EXPECT_EQ(k.queries_to_ask(0), 8);
  EXPECT_EQ(k.queries_to_ask(16), 4);
  EXPECT_EQ(k.queries_to_ask(20), 0);
}

// Episodes of 5 steps; `finished` of them done, then 3 steps of the one in progress.
StepStore store_of_episodes(int64_t capacity, int64_t finished, int64_t* stored) {
  StepStore store(capacity, 1, 8, FrameKeeping::None, nullptr);
  int64_t slot = 0, n = 0;
  for (int64_t e = 0; e <= finished; ++e)
    for (int64_t t = 0; t < (e < finished ? 5 : 3); ++t) {
      StepInfo info;
      info.episode = e;
      info.episode_step = t;
      store.put(slot, info, nullptr, nullptr);
      slot = (slot + 1) % capacity;
      ++n;
    }
  *stored = std::min(n, capacity);
  return store;
}

TEST(QueryPool, OnlyRecentFinishedEpisodesAndNeverTheirLastStep) {
  int64_t stored = 0;
  const StepStore store = store_of_episodes(100, 6, &stored);
  std::mt19937_64 rng(1);
  const auto ends = sample_segment_ends(store, stored, 6, QueryPool{2, 2}, 2000, rng);
  std::map<int64_t, int64_t> by_episode;
  std::set<int64_t> steps;
  for (auto s : ends) ++by_episode[store.info(s).episode], steps.insert(store.info(s).episode_step);
  EXPECT_EQ(by_episode.size(), 2u);  // episodes 4 and 5
  EXPECT_GT(by_episode[4], 0);
  EXPECT_GT(by_episode[5], 0);
  EXPECT_EQ(steps, (std::set<int64_t>{1, 2, 3}));  // a whole segment of 2, never step 4 (the last)
}

TEST(QueryPool, AWrappedBufferKnowsItsEpisodesLastSteps) {
  int64_t stored = 0;
  const StepStore store = store_of_episodes(12, 6, &stored);  // holds steps of episodes 4, 5, 6
  std::mt19937_64 rng(2);
  for (auto s : sample_segment_ends(store, stored, 6, QueryPool{1, 100}, 500, rng)) {
    const StepInfo i = store.info(s);
    EXPECT_LT(i.episode, 6);
    EXPECT_NE(i.episode_step, 4);
  }
}

TEST(QueryPool, ZeroMeansEveryStoredSegmentAsBefore) {
  int64_t stored = 0;
  const StepStore store = store_of_episodes(100, 3, &stored);
  std::mt19937_64 rng(3);
  std::set<int64_t> episodes, steps;
  for (auto s : sample_segment_ends(store, stored, 3, QueryPool{1, 0}, 2000, rng))
    episodes.insert(store.info(s).episode), steps.insert(store.info(s).episode_step);
  EXPECT_EQ(episodes, (std::set<int64_t>{0, 1, 2, 3}));  // the episode in progress too
  EXPECT_EQ(steps.count(4), 1u);
}

TEST(QueryPool, BeforeAnyEpisodeEndsTheEpisodeInProgressServes) {
  int64_t stored = 0;
  const StepStore store = store_of_episodes(100, 0, &stored);
  std::mt19937_64 rng(4);
  const auto ends = sample_segment_ends(store, stored, 0, QueryPool{2, 100}, 10, rng);
  EXPECT_EQ(ends.size(), 10u);
  for (auto s : ends) EXPECT_GE(store.info(s).episode_step, 1);
  EXPECT_NE(error_of([&] { sample_segment_ends(store, stored, 0, QueryPool{4, 100}, 1, rng); }).find("no stored segment"),
            std::string::npos);
}

TEST(CheckpointState, SavesAndLoadsEveryField) {
  int64_t step = 12;
  double acc = NAN, a = 1.5, b = -2;
  std::vector<int64_t> labels = {0, 2, 1};
  std::mt19937_64 rng(9);
  rng();
  auto fields = [&] {
    return std::vector<StateField>{plain_field("step", step), maybe_nan_field("acc", acc), array_field("pair", true, a, b),
                                   plain_field("labels", labels), rng_field("rng", rng)};
  };
  const nlohmann::json saved = save_state(fields());
  const uint64_t next = std::mt19937_64(rng)();
  step = 0, a = b = 0, labels.clear(), acc = 3;
  rng.seed(1);
  load_state(fields(), saved, "state.json");
  EXPECT_EQ(step, 12);
  EXPECT_TRUE(std::isnan(acc));
  EXPECT_EQ(a, 1.5);
  EXPECT_EQ(b, -2);
  EXPECT_EQ(labels, (std::vector<int64_t>{0, 2, 1}));
  EXPECT_EQ(rng(), next);
}

TEST(CheckpointState, AMissingOrMistypedFieldIsOneLineNamingIt) {
  int64_t step = 0, rows = 7;
  const std::vector<StateField> fields = {plain_field("step", step), plain_field("rows", rows, kOptionalField)};
  load_state(fields, nlohmann::json{{"step", 4}}, "x/state.json");  // an older checkpoint without "rows"
  EXPECT_EQ(step, 4);
  EXPECT_EQ(rows, 7);
  EXPECT_EQ(error_of([&] { load_state(fields, nlohmann::json{{"rows", 1}}, "x/state.json"); }),
            "x/state.json: \"step\" is missing (not a checkpoint of erlvlm?)");
  EXPECT_NE(error_of([&] { load_state(fields, nlohmann::json{{"step", "four"}}, "x/state.json"); })
                .find("x/state.json: \"step\" has the wrong type"),
            std::string::npos);
}

TEST(MetricsTable, HeaderAndRowsComeFromOneColumnList) {
  struct Row {
    int n;
    double v;
  };
  const std::vector<Column<Row>> columns = {{"n", [](const Row& r) { return std::to_string(r.n); }},
                                            {"v", [](const Row& r) { return csv_number(r.v); }}};
  EXPECT_EQ(csv_header(columns), "n,v\n");
  EXPECT_EQ(csv_row(columns, Row{3, 0.1234567}), "3,0.123457\n");
  EXPECT_EQ(csv_row(columns, Row{4, NAN}), "4,\n");
}

TEST(MetricsTable, LastNumberInAColumnSkipsEmptyCells) {
  const fs::path dir = erlvlm::testing::scratch_dir("metrics-table");
  const fs::path file = dir / "m.csv";
  write_file_atomic(file.string(), "step,eval_success,x\n1,0.5,a\n2,,b\n3,0.25,c\n4,,d\n");
  EXPECT_EQ(last_number_in_column(file.string(), "eval_success"), 0.25);
  EXPECT_TRUE(std::isnan(last_number_in_column(file.string(), "missing")));
  EXPECT_TRUE(std::isnan(last_number_in_column((dir / "absent.csv").string(), "step")));
}

TEST(StepStore, KeepsEachStepsInfoAndSavesIt) {
  StepStore store(4, 2, 8, FrameKeeping::None, nullptr);
  StepInfo info;
  info.episode = 3, info.episode_step = 7, info.progress = 0.5, info.success = true, info.true_reward = -1.25;
  store.put(2, info, nullptr, nullptr);
  torch::serialize::OutputArchive out;
  store.save(out);
  std::ostringstream bytes;
  out.save_to(bytes);
  StepStore loaded(4, 2, 8, FrameKeeping::None, nullptr);
  torch::serialize::InputArchive in;
  std::istringstream from(bytes.str());
  in.load_from(from);
  loaded.load(in, 3);
  const StepInfo back = loaded.info(2);
  EXPECT_EQ(back.episode, 3);
  EXPECT_EQ(back.episode_step, 7);
  EXPECT_EQ(back.progress, 0.5);
  EXPECT_TRUE(back.success);
  EXPECT_EQ(back.true_reward, -1.25);
  EXPECT_EQ(loaded.info(0).episode, -1);  // never written
  EXPECT_FLOAT_EQ(loaded.true_rewards(torch::tensor({2}, torch::kInt64))[0].item<float>(), -1.25f);
}

TEST(RewardScale, RatedSpanIsTheMeanOfTheLowestAndTheHighestClassPresent) {
  auto r = torch::tensor({0.1, 0.3, 0.9, 0.5, 0.7}, torch::kFloat64);
  // Classes 0 and 2 of three: the middle class is not an end.
  auto span = rated_span_of(r, {0, 0, 2, 1, 2});
  ASSERT_TRUE(span.has_value());
  EXPECT_DOUBLE_EQ(span->first, 0.2);
  EXPECT_DOUBLE_EQ(span->second, 0.8);
  // Without the top class the highest present is the end (Average before any Good).
  span = rated_span_of(r, {0, 1, 1, 0, 1});
  ASSERT_TRUE(span.has_value());
  EXPECT_DOUBLE_EQ(span->first, 0.3);
  EXPECT_NEAR(span->second, (0.3 + 0.9 + 0.7) / 3, 1e-12);
  EXPECT_FALSE(rated_span_of(r, {1, 1, 1, 1, 1}).has_value());  // one class: no scale to read
  EXPECT_FALSE(rated_span_of(torch::zeros({0}), {}).has_value());
}

// A step store keeping frames asks for an env (it could re-render them); these tests give frames.
std::unique_ptr<env::Env> any_env() {
  return env::make_env(Config::resolve(env::env_config_schema(), {}, {"task=drawer-open"}));
}

// Fills a buffer of `n` steps whose frames differ and returns their raw model rewards.
torch::Tensor fill_steps(rl::ReplayBuffer& buffer, StepStore& store, reward::RewardEnsemble& ensemble, int64_t n,
                         int64_t image_size) {
  auto frames = torch::randint(0, 256, {n, 3, image_size, image_size}, torch::kUInt8);
  const float zero = 0;
  const std::vector<double> sim_state{0.0};
  for (int64_t i = 0; i < n; ++i) {
    buffer.add(&zero, &zero, 0.0f, &zero, false, false);
    store.put(i, StepInfo{}, &sim_state, frames[i].data_ptr<uint8_t>());
  }
  return ensemble.mean_rewards(frames).to(torch::kFloat64).flatten();
}

TEST(RewardScale, RatedMapsTheSpanTo0And1AndNewStepsGetTheSameMap) {
  torch::manual_seed(3);
  LoopSettings s = loop_settings_from(resolve_train_config({}, {"image_size=47", "reward_normalize=rated"}));
  EXPECT_EQ(s.reward_scale, RewardScale::Rated);
  reward::NetSpec spec;
  spec.image_size = 47;
  reward::RewardEnsemble ensemble(spec, 7);
  rl::ReplayBuffer buffer(16, 1, 1);
  StepStore store(16, 1, 47, FrameKeeping::Raw, any_env());
  StepRewards rewards(s, 16, &ensemble);
  auto raw = fill_steps(buffer, store, ensemble, 6, 47);
  const double low = raw[0].item<double>(), high = raw[1].item<double>();
  ASSERT_GT(std::abs(high - low), 1e-6);
  rewards.relabel(buffer, store, std::make_pair(low, high));
  auto expected = (raw - low) / (high - low);
  EXPECT_TRUE(torch::allclose(buffer.rewards().to(torch::kFloat64).flatten(), expected, 1e-4, 1e-5));
  EXPECT_NEAR(buffer.rewards().flatten()[0].item<float>(), 0.0, 1e-5);
  EXPECT_NEAR(buffer.rewards().flatten()[1].item<float>(), 1.0, 1e-5);

  // A new step's reward comes through the same map.
  auto frame = torch::randint(0, 256, {1, 3, 47, 47}, torch::kUInt8);
  std::memcpy(rewards.next_pending_frame(buffer), frame.data_ptr<uint8_t>(), frame.numel());
  const float zero = 0;
  buffer.add_pending(&zero, &zero, &zero, false, false);
  const double got = rewards.reward_pending(buffer);
  EXPECT_NEAR(got, (ensemble.mean_rewards(frame).flatten()[0].item<double>() - low) / (high - low), 1e-4);

  // Without a span (one class rated so far) or with a degenerate one, the last map stays.
  StepRewards same(s, 16, &ensemble);
  same.relabel(buffer, store, std::make_pair(low, high));
  same.relabel(buffer, store, std::nullopt);
  same.relabel(buffer, store, std::make_pair(high, high));
  EXPECT_NEAR(buffer.rewards().flatten()[1].item<float>(), 1.0, 1e-5);
}

TEST(RewardScale, BufferStandardisesAndNoneKeepsTheModelsOwn) {
  torch::manual_seed(4);
  reward::NetSpec spec;
  spec.image_size = 47;
  reward::RewardEnsemble ensemble(spec, 8);
  for (const std::string mode : {"buffer", "true", "none", "false"}) {
    LoopSettings s = loop_settings_from(resolve_train_config({}, {"image_size=47", "reward_normalize=" + mode}));
    rl::ReplayBuffer buffer(16, 1, 1);
    StepStore store(16, 1, 47, FrameKeeping::Raw, any_env());
    StepRewards rewards(s, 16, &ensemble);
    auto raw = fill_steps(buffer, store, ensemble, 8, 47);
    rewards.relabel(buffer, store, std::make_pair(0.0, 1.0));  // ignored by both
    auto r = buffer.rewards().to(torch::kFloat64).flatten();
    if (mode == "buffer" || mode == "true") {
      EXPECT_NEAR(r.mean().item<double>(), 0.0, 1e-4) << mode;
      EXPECT_NEAR(r.std().item<double>(), 1.0, 1e-4) << mode;
    } else {
      EXPECT_TRUE(torch::allclose(r, raw, 1e-5, 1e-6)) << mode;
    }
  }
  EXPECT_EQ(error_of([] { resolve_train_config({}, {"method=rl-vlm-f", "reward_normalize=rated"}); }),
            "reward_normalize=rated maps rating classes to 0 and 1: method=rl-vlm-f has preferences, not classes "
            "(use buffer or none)");
}

}  // namespace
}  // namespace erlvlm::train
