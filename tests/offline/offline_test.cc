// Offline rating, relabelling and IQL/BC training on small datasets built in memory.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "../common/error_of.h"
#include "../common/scratch_dir.h"
#include "erlvlm/core/system.h"
#include "erlvlm/data/demonstrations.h"
#include "erlvlm/offline/offline_train.h"
#include "erlvlm/offline/rate.h"
#include "erlvlm/offline/relabel.h"
#include "erlvlm/reward/archive_file.h"
#include "erlvlm/reward/dataset.h"
#include "erlvlm/reward/ensemble.h"
#include "erlvlm/rl/iql.h"
#include "erlvlm/teacher/teacher.h"
#include "erlvlm/train/metrics_table.h"

namespace erlvlm::offline {
namespace {
namespace fs = std::filesystem;
using erlvlm::testing::error_of;
using erlvlm::testing::scratch_dir;
using json = nlohmann::json;

constexpr int64_t kSteps = 10;

// A corridor: the state is (x, 1). A good demo steps right from x = 0 and succeeds at its last
// step; a bad one steps left and fails. Both start at x = 0 with opposite actions there, so only
// the reward tells which action is better. Frames show x as a grey level.
// With `gripper` a second action dimension closes (+1) in the good demos and opens (-1) in the bad.
data::Dataset corridor(int good, int bad, int image_size = 16, bool gripper = false) {
  data::Dataset ds;
  for (int i = 0; i < good + bad; ++i) {
    const bool ok = i % 2 == 0 ? i / 2 < good : i / 2 >= bad;  // interleaved
    const float dir = ok ? 1.0f : -1.0f;
    data::Demo d;
    d.name = "demo_" + std::to_string(i);
    d.action_dim = gripper ? 2 : 1;
    data::FloatArray state, progress, success;
    state.dim = 2;
    data::ImageArray frames;
    frames.height = frames.width = image_size;
    for (int64_t t = 0; t < kSteps; ++t) {
      const float x = dir * 0.1f * static_cast<float>(t);
      state.values.insert(state.values.end(), {x, 1.0f});
      d.actions.push_back(dir * 0.8f);
      if (gripper) d.actions.push_back(ok ? 1.0f : -1.0f);
      d.rewards.push_back(0);
      d.dones.push_back(t == kSteps - 1);
      progress.values.push_back(ok ? static_cast<float>(t) / (kSteps - 1) : 0.0f);
      success.values.push_back(ok && t >= kSteps - 2);  // solved at step 8: frame 9 shows it
      frames.pixels.insert(frames.pixels.end(), static_cast<size_t>(image_size * image_size * 3),
                           static_cast<uint8_t>(127 + 120 * x));
    }
    d.state_obs["state"] = state;
    d.image_obs["image"] = frames;
    d.per_step["progress"] = progress;
    d.per_step["success"] = success;
    d.attributes["success"] = ok;
    ds.demos.push_back(std::move(d));
  }
  return ds;
}

std::string write_corridor(const std::string& dir, int good, int bad, int image_size = 16) {
  const std::string path = (fs::path(dir) / "corridor.hdf5").string();
  data::write_hdf5(corridor(good, bad, image_size), path);
  return path;
}

Config offline_config(const std::string& data, std::vector<std::string> more = {}) {
  std::vector<std::string> o = {"data=" + data, "reward=sparse", "iql.hidden=64", "iql.batch_size=128", "iql.lr=1e-3",
                                "eval_frequency=100", "save_interval=100", "show_progress=false"};
  o.insert(o.end(), more.begin(), more.end());
  return resolve_offline_config({}, o);
}

train::TrainResult train_run(const Config& c, const std::string& run_dir, bool resume = false, int64_t stop_after = 0) {
  train::TrainOptions o;
  o.run_dir = run_dir;
  o.resume = resume;
  o.show_progress = false;
  o.stop_after_step = stop_after;
  return run_offline_training(c, o);
}

// The mean action of the run's last checkpoint at the corridor's start.
double start_action(const std::string& run_dir, const Config& c) {
  rl::IqlSettings s;
  s.hidden = c.get_int("iql.hidden");
  rl::IqlAgent agent(2, 1, s, 0);
  torch::serialize::InputArchive a, sub;
  reward::load_archive_file(a, (fs::path(run_dir) / "checkpoints/latest/state.pt").string());
  a.read("agent", sub);
  agent.load(sub);
  const float obs[2] = {0, 1};
  float act = 0;
  agent.act(obs, &act, false);
  return act;
}

TEST(OfflineRewards, SparseMarksTheLastStepOfSuccessfulDemos) {
  data::Dataset ds = corridor(1, 1);
  const auto sparse = step_rewards(ds, RewardSource::Sparse, "f.hdf5");
  ASSERT_EQ(sparse.size(), 2u * kSteps);
  float total = 0;
  for (float r : sparse) total += r;
  EXPECT_EQ(total, 1.0f);
  EXPECT_EQ(sparse[kSteps - 1], 1.0f);  // demo_0 is the good one
  // Without any word of success, every demo's last step (the paper's demos all succeed).
  for (auto& d : ds.demos) d.attributes.erase("success"), d.per_step.erase("success");
  const auto every_end = step_rewards(ds, RewardSource::Sparse, "f.hdf5");
  EXPECT_EQ(every_end[kSteps - 1], 1.0f);
  EXPECT_EQ(every_end[2 * kSteps - 1], 1.0f);
  const std::string e = error_of([&] { step_rewards(ds, RewardSource::Learned, "f.hdf5"); });
  EXPECT_NE(e.find("f.hdf5: /data/demo_0/rewards_learned: missing"), std::string::npos) << e;
}

TEST(OfflineTrain, IqlTakesTheSuccessfulDemosActionWhereBcAverages) {
  torch::set_num_threads(1);
  const std::string dir = scratch_dir("offline_iql_vs_bc");
  const std::string data = write_corridor(dir, 10, 10);
  // A faster target than the paper's 0.005: the reward must travel back 10 steps within the test.
  const Config iql = offline_config(data, {"algo=iql", "reward=sparse", "num_train_steps=1500", "iql.target_tau=0.05"});
  const Config bc = offline_config(data, {"algo=bc", "num_train_steps=1500", "report_group=corridor bc, 1500 steps"});
  train_run(iql, dir + "/iql");
  train_run(bc, dir + "/bc");
  EXPECT_GT(start_action(dir + "/iql", iql), 0.4);
  EXPECT_LT(std::abs(start_action(dir + "/bc", bc)), 0.3);
  // The run directory reads like an online one: a metrics row per evaluation, run.json's method.
  const json info = read_json_file(dir + "/iql/run.json");
  EXPECT_EQ(info["method"], "iql-sparse");
  EXPECT_EQ(info["kind"], "offline");
  EXPECT_EQ(read_json_file(dir + "/bc/run.json")["method"], "bc");
  // report_group names the run's group in erlvlm report, as online; by default none.
  EXPECT_EQ(read_json_file(dir + "/bc/run.json")["group"], "corridor bc, 1500 steps");
  EXPECT_EQ(info["group"], "");
  EXPECT_FALSE(std::isnan(train::last_number_in_column(dir + "/iql/metrics.csv", "critic_loss")));
  EXPECT_TRUE(std::isnan(train::last_number_in_column(dir + "/bc/metrics.csv", "critic_loss")));
}

TEST(OfflineTrain, ADiscreteGripperIsWeightedByItsClassFrequencyInTheDataset) {
  torch::set_num_threads(1);
  const std::string dir = scratch_dir("offline_gripper");
  const std::string data = (fs::path(dir) / "gripper.hdf5").string();
  data::write_hdf5(corridor(3, 1, 16, true), data);  // 30 closing steps, 10 opening
  const Config c = offline_config(data, {"algo=bc", "num_train_steps=100", "iql.discrete_gripper=true"});
  train_run(c, dir + "/bc");
  const json weights = read_json_file(dir + "/bc/run.json")["data"]["gripper_class_weights"];
  ASSERT_EQ(weights.size(), 2u);
  EXPECT_DOUBLE_EQ(weights[0].get<double>(), 40.0 / 20.0);
  EXPECT_DOUBLE_EQ(weights[1].get<double>(), 40.0 / 60.0);
  // One action dimension leaves no arm: refused in one line naming the file, nothing created.
  const std::string one_dim = write_corridor(dir, 1, 1);
  const std::string e = error_of([&] {
    train_run(offline_config(one_dim, {"algo=bc", "iql.discrete_gripper=true"}), dir + "/one");
  });
  EXPECT_EQ(e, one_dim + ": iql.discrete_gripper needs >= 2 action dimensions, the actions have 1");
  EXPECT_FALSE(fs::exists(dir + "/one"));
}

std::string metrics_without_wall_time(const std::string& file) {
  std::ifstream in(file);
  std::string line, out;
  while (std::getline(in, line)) {
    // Drop the last two columns (wall_s, updates_per_s): they measure this machine.
    for (int k = 0; k < 2; ++k) line = line.substr(0, line.rfind(','));
    out += line + "\n";
  }
  return out;
}

TEST(OfflineTrain, AKilledRunResumesToTheUninterruptedResult) {
  torch::set_num_threads(1);
  const std::string dir = scratch_dir("offline_resume");
  const std::string data = write_corridor(dir, 3, 3);
  const Config c = offline_config(data, {"num_train_steps=400"});
  train_run(c, dir + "/whole");
  const auto stopped = train_run(c, dir + "/killed", false, 250);  // as if killed at step 250
  EXPECT_EQ(stopped.steps, 250);
  const auto resumed = train_run(c, dir + "/killed", true);
  EXPECT_EQ(resumed.steps, 400);
  EXPECT_EQ(metrics_without_wall_time(dir + "/killed/metrics.csv"), metrics_without_wall_time(dir + "/whole/metrics.csv"));
  EXPECT_EQ(start_action(dir + "/killed", c), start_action(dir + "/whole", c));

  // A resume on another dataset (here: rewards relabelled since) is refused, naming both.
  const std::string other = (fs::path(dir) / "corridor.hdf5").string();
  data::write_hdf5(corridor(2, 4), other);
  const std::string e = error_of([&] { train_run(offline_config(other, {"num_train_steps=500"}), dir + "/killed", true); });
  EXPECT_NE(e.find("cannot resume"), std::string::npos) << e;
  const std::string e2 = error_of([&] { train_run(offline_config(data, {"num_train_steps=500", "iql.beta=1"}), dir + "/whole", true); });
  EXPECT_NE(e2.find("iql.beta"), std::string::npos) << e2;
}

TEST(OfflineTrain, BadSettingsAreRefusedBeforeAnyWork) {
  EXPECT_NE(error_of([] { resolve_offline_config({}, {"data=/nonexistent.hdf5"}); }).find("/nonexistent.hdf5: no such file"),
            std::string::npos);
  EXPECT_NE(error_of([] { resolve_offline_config({}, {}); }).find("needs data="), std::string::npos);
  const std::string dir = scratch_dir("offline_bad_settings");
  const std::string data = write_corridor(dir, 1, 1);
  EXPECT_NE(error_of([&] { resolve_offline_config({}, {"data=" + data, "algo=cql"}); }).find("algo"), std::string::npos);
  EXPECT_NE(error_of([&] { resolve_offline_config({}, {"data=" + data, "iql.expectile=1"}); }).find("iql.expectile"),
            std::string::npos);
  // reward=learned on a dataset never relabelled: one line, and no run directory left behind.
  const std::string e = error_of([&] { train_run(offline_config(data, {"reward=learned"}), dir + "/run"); });
  EXPECT_NE(e.find("rewards_learned: missing"), std::string::npos) << e;
  EXPECT_FALSE(fs::exists(dir + "/run"));
}

Config synthetic_teacher_config() {
  return Config::resolve(teacher::teacher_config_schema(), {},
                         {"teacher.kind=synthetic", "task_description=\"walk right\"", "num_ratings=3"});
}

reward::DatasetInfo info_of(const Config& c) {
  reward::DatasetInfo info;
  info.num_ratings = c.get_int("num_ratings");
  info.rating_labels = teacher::resolve_labels(c);
  info.task_description = c.get_string("task_description");
  return info;
}

TEST(OfflineRate, TheChosenFramesBecomeARatingDatasetTheRewardModuleReads) {
  const std::string dir = scratch_dir("offline_rate");
  const data::Dataset ds = corridor(2, 2);
  const Config tc = synthetic_teacher_config();
  auto teacher = teacher::make_teacher(tc);
  RateSettings s;
  s.every = 3;  // steps 0, 3, 6, 9 of each demo
  s.progress_goal = 1;
  const RateSummary sum = rate_dataset(ds, "corridor", *teacher, info_of(tc), s, dir + "/ratings", false);
  EXPECT_EQ(sum.frames, 16);
  EXPECT_EQ(sum.rated, 16);
  const reward::RatingDataset rated = reward::load_rating_dataset(dir + "/ratings");
  ASSERT_EQ(rated.entries.size(), 16u);
  EXPECT_EQ(rated.entries[1].frames[0], "images/demo_0_000003.png");
  EXPECT_EQ(load_image(dir + "/ratings/" + rated.entries[1].frames[0]).width, 16);
  // The top class means success: only the good demos' last frames can have it.
  int good = 0;
  for (const auto& e : rated.entries)
    if (e.rating == 2) {
      ++good;
      EXPECT_NE(e.frames[0].find("_000009.png"), std::string::npos) << e.frames[0];
    }
  EXPECT_EQ(good, 2);  // frame 9 of each good demo
  // A budget samples that many frames; a non-empty --out is refused without --force.
  s.budget = 5;
  EXPECT_EQ(frames_to_rate(ds, s).size(), 5u);
  EXPECT_NE(error_of([&] { rate_dataset(ds, "corridor", *teacher, info_of(tc), s, dir + "/ratings", false); }).find("not empty"),
            std::string::npos);
  EXPECT_EQ(rate_dataset(ds, "corridor", *teacher, info_of(tc), s, dir + "/ratings", true).rated, 5);
  EXPECT_EQ(reward::load_rating_dataset(dir + "/ratings", false).entries.size(), 5u);
}

TEST(OfflineRate, AFailedQueryIsNeverARating) {
  const std::string dir = scratch_dir("offline_rate_failures");
  data::Dataset ds = corridor(1, 1);
  ds.demos[1].per_step.clear();  // no ground truth: the synthetic teacher cannot rate it
  const Config tc = synthetic_teacher_config();
  auto teacher = teacher::make_teacher(tc);
  RateSettings s;
  s.progress_goal = 1;
  const RateSummary sum = rate_dataset(ds, "corridor", *teacher, info_of(tc), s, dir + "/out", false);
  EXPECT_EQ(sum.rated, kSteps);
  EXPECT_EQ(sum.failed, kSteps);
  const reward::RatingDataset rated = reward::load_rating_dataset(dir + "/out", false);
  for (const auto& e : rated.entries) EXPECT_EQ(e.frames[0].rfind("images/demo_0_", 0), 0u) << e.frames[0];
}

TEST(OfflineRelabel, WritesTheModelsRewardOfEveryFrameIntoANewFile) {
  torch::set_num_threads(1);
  const std::string dir = scratch_dir("offline_relabel");
  const std::string data = write_corridor(dir, 2, 1, 47);
  reward::NetSpec spec;
  spec.image_size = 47;
  reward::RewardEnsemble model(spec, 3);
  model.save(dir + "/model");
  const std::string before = read_file(data);
  RelabelSettings s;
  const RelabelSummary sum = relabel_dataset(data, dir + "/model", dir + "/relabelled.hdf5", s);
  EXPECT_EQ(sum.frames, 3 * kSteps);
  EXPECT_EQ(read_file(data), before);  // the input is never touched
  const data::Dataset out = data::read_hdf5(dir + "/relabelled.hdf5");
  const data::Dataset in = corridor(2, 1, 47);
  const auto sparse = step_rewards(in, RewardSource::Sparse, data);
  reward::RewardEnsemble loaded = reward::RewardEnsemble::load(dir + "/model");
  size_t row = 0;
  for (size_t d = 0; d < out.demos.size(); ++d) {
    const auto& learned = out.demos[d].per_step.at(kLearnedRewardKey).values;
    const auto& img = in.demos[d].image_obs.at("image");
    auto frames = torch::from_blob(const_cast<uint8_t*>(img.pixels.data()), {kSteps, 47, 47, 3}, torch::kUInt8)
                      .permute({0, 3, 1, 2})
                      .contiguous();
    const auto expected = loaded.mean_rewards(frames);
    for (int64_t t = 0; t < kSteps; ++t, ++row) {
      EXPECT_NEAR(learned[t], expected[std::min(t + 1, kSteps - 1)].item<float>(), 1e-5);  // the state reached
      EXPECT_EQ(out.demos[d].per_step.at(kSparseRewardKey).values[t], sparse[row]);
    }
    EXPECT_EQ(out.demos[d].rewards, in.demos[d].rewards);  // the environment's reward stays
  }
  EXPECT_NE(error_of([&] { relabel_dataset(data, dir + "/model", data, s); }).find("never touches its input"),
            std::string::npos);
  EXPECT_NE(error_of([&] { relabel_dataset(data, dir + "/model", dir + "/relabelled.hdf5", s); }).find("--force"),
            std::string::npos);
}

}  // namespace
}  // namespace erlvlm::offline
