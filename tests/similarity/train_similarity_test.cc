// clip-score and roboclip in the loop: the buffer's rewards are the model's scores (relabelled like
// the learned reward, or RoboCLIP's at each episode's last step only), the model folder is checked
// before a run starts, and a short run per method end to end.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/env/env.h"
#include "erlvlm/reward/archive_file.h"
#include "erlvlm/rl/replay_buffer.h"
#include "erlvlm/train/train.h"
#include "models_fixture.h"
#include "settings.h"
#include "step_rewards.h"
#include "step_store.h"

namespace erlvlm::train {
namespace {
namespace fs = std::filesystem;
using similarity::ModelKind;
using similarity::SimilarityModel;
using similarity::testing::kSkipMessage;
using similarity::testing::models_dir;
using similarity::testing::pixel_frames;

std::vector<std::string> tiny(std::vector<std::string> extra);

// Adds `n` steps whose frames are pixel_frames(n, S, S, first), rewarded at the end.
void add_frame_steps(StepRewards& rewards, rl::ReplayBuffer& buffer, StepStore& store, int64_t n, int64_t S,
                     int64_t first) {
  const auto frames = pixel_frames(n, S, S, first);
  const float obs[2] = {0, 0}, act[1] = {0};
  const std::vector<double> state = {0};
  for (int64_t i = 0; i < n; ++i) {
    uint8_t* frame = rewards.next_pending_frame(buffer);
    std::copy_n(frames.data() + i * 3 * S * S, 3 * S * S, frame);
    store.put(buffer.next_slot(), StepInfo{}, &state, frame);
    buffer.add_pending(obs, act, obs, false, false);
  }
  rewards.reward_pending(buffer);
}

torch::Tensor scores_of(const SimilarityModel& model, int64_t n, int64_t S, int64_t first) {
  auto v = pixel_frames(n, S, S, first);
  return model.frame_scores(torch::from_blob(v.data(), {n, 3, S, S}, torch::kUInt8), 4);
}

TEST(SimilarityRewards, ClipScoreIsEachStepsRewardAndItsRelabelling) {
  const std::string dir = models_dir();
  if (dir.empty()) GTEST_SKIP() << kSkipMessage;
  SimilarityModel model(dir + "/image", ModelKind::Image);
  LoopSettings s;
  s.method = Method::ClipScore;
  s.image_size = 20;  // resized to the model's 16
  s.reward_infer_batch = 3;
  ASSERT_TRUE(s.frame_reward());
  ASSERT_FALSE(s.learned_reward());
  rl::ReplayBuffer buffer(16, 2, 1);
  StepStore store(16, 1, s.image_size, FrameKeeping::Raw, env::make_env(resolve_train_config({}, tiny({}))));
  StepRewards rewards(s, 16, nullptr, &model);
  add_frame_steps(rewards, buffer, store, 6, s.image_size, 0);
  const auto want = scores_of(model, 6, s.image_size, 0);
  const auto rewards_now = [&] { return buffer.rewards().flatten(); };
  EXPECT_TRUE(torch::allclose(rewards_now(), want, 1e-6, 1e-6)) << rewards_now() << want;
  rewards.relabel(buffer, store);  // the scores stay
  EXPECT_TRUE(torch::allclose(rewards_now(), want, 1e-6, 1e-6));
  EXPECT_FLOAT_EQ(rewards.model_reward(store.frames(torch::tensor({int64_t{2}}))[0].data_ptr<uint8_t>()),
                  want[2].item<float>());

  // reward_normalize=buffer: standardised over the buffer, and new steps get the same map.
  s.reward_scale = RewardScale::Buffer;
  buffer.rewards().fill_(7);  // relabelling reads the frames again
  rewards.relabel(buffer, store);
  const double mean = want.mean().item<double>(), std = want.std().item<double>();
  EXPECT_TRUE(torch::allclose(rewards_now(), (want - mean) / std, 1e-5, 1e-5));
  add_frame_steps(rewards, buffer, store, 2, s.image_size, 30);
  const auto more = (scores_of(model, 2, s.image_size, 30).to(torch::kFloat64) - mean) / std;
  EXPECT_TRUE(torch::allclose(rewards_now().slice(0, 6, 8).to(torch::kFloat64), more, 1e-5, 1e-5));
}

TEST(SimilarityRewards, RoboClipScoresEachEpisodeFromItsOwnFrames) {
  const std::string dir = models_dir();
  if (dir.empty()) GTEST_SKIP() << kSkipMessage;
  SimilarityModel model(dir + "/video", ModelKind::Video);
  LoopSettings s;
  s.method = Method::RoboClip;
  s.image_size = 12;
  ASSERT_TRUE(s.episode_reward());
  ASSERT_FALSE(s.frame_reward());
  StepRewards rewards(s, 100, nullptr, &model);
  for (auto [n, first] : std::vector<std::pair<int64_t, int64_t>>{{10, 20}, {3, 70}, {10, 20}}) {
    auto frames = pixel_frames(n, 12, 12, first);
    for (int64_t i = 0; i < n; ++i) std::copy_n(frames.data() + i * 3 * 144, 3 * 144, rewards.next_episode_frame());
    const float want = model.episode_score(torch::from_blob(frames.data(), {n, 3, 12, 12}, torch::kUInt8));
    EXPECT_FLOAT_EQ(rewards.end_episode(), want) << n << " frames";
  }
}

// ---- Runs ----------------------------------------------------------------------------------

fs::path scratch(const std::string& name) {
  fs::path p = fs::path(ERLVLM_BINARY_DIR) / "test_similarity_runs" / name;
  fs::remove_all(p);
  fs::create_directories(p.parent_path());
  return p;
}

// test_train's tiny run (48 px, 50-step episodes, 300 steps), from random starts: at 48 px the
// fixed start's frames do not change before the arm reaches the cube.
std::vector<std::string> tiny(std::vector<std::string> extra) {
  std::vector<std::string> o = {"task=sweep-into", "image_size=48", "max_episode_steps=50", "num_train_steps=300",
                                "num_seed_steps=60", "num_unsup_steps=60", "num_interact=60", "eval_frequency=100",
                                "num_eval_episodes=1", "save_interval=100", "reset_update=5", "sac.hidden=32",
                                "sac.layers=2", "sac.batch_size=32", "seed=3", "threads=1", "progress=false", "init=random"};
  for (auto& e : extra) o.push_back(std::move(e));
  return o;
}

std::vector<std::string> clip_run(const std::string& dir) {
  return tiny({"method=clip-score", "clip.model_dir=" + dir + "/image", "task_description=The green cube is in the hole."});
}
std::vector<std::string> roboclip_run(const std::string& dir) {
  return tiny({"method=roboclip", "roboclip.model_dir=" + dir + "/video", "task_description=robot sweeping"});
}

TrainResult train(const fs::path& run, const std::vector<std::string>& overrides) {
  TrainOptions o;
  o.run_dir = run.string();
  o.show_progress = false;
  return run_training(resolve_train_config({}, overrides), o);
}

// The last checkpoint's replay buffer tensor `key` and its store's tensor `store_key`.
torch::Tensor checkpoint_tensor(const fs::path& run, const std::string& part, const std::string& key) {
  torch::serialize::InputArchive a, inner;
  reward::load_archive_file(a, (run / "checkpoints/latest/state.pt").string());
  a.read(part, inner);
  torch::Tensor t;
  inner.read(key, t);
  return t;
}

std::string metrics_cell(const fs::path& run, const std::string& column) {
  std::ifstream in(run / "metrics.csv");
  std::string header, line, last;
  std::getline(in, header);
  while (std::getline(in, line)) last = line;
  auto split = [](const std::string& s) {
    std::vector<std::string> out;
    std::stringstream ss(s + ",");
    for (std::string c; std::getline(ss, c, ',');) out.push_back(c);
    return out;
  };
  const auto h = split(header), c = split(last);
  const size_t at = std::find(h.begin(), h.end(), column) - h.begin();
  return at < c.size() ? c[at] : "missing";
}

// A whole run of `overrides` in scratch folder `name`, which asks no teacher anything.
fs::path run_asking_nothing(const std::string& name, const std::vector<std::string>& overrides) {
  const fs::path run = scratch(name);
  const auto r = train(run, overrides);
  EXPECT_EQ(r.steps, 300);
  EXPECT_EQ(r.queries_spent, 0);
  EXPECT_EQ(read_file((run / "ratings.jsonl").string()), "");
  EXPECT_FALSE(fs::exists(run / "sessions.csv"));
  return run;
}

TEST(SimilarityTrain, ClipScoreRunRewardsEveryStoredFrameWithItsScore) {
  const std::string dir = models_dir();
  if (dir.empty()) GTEST_SKIP() << kSkipMessage;
  const fs::path run = run_asking_nothing("clip-score", clip_run(dir));
  const auto rewards = checkpoint_tensor(run, "buffer", "reward").slice(0, 0, 300).flatten();
  const auto frames = checkpoint_tensor(run, "store", "frames").slice(0, 0, 300);
  SimilarityModel model(dir + "/image", ModelKind::Image);
  EXPECT_TRUE(torch::allclose(rewards, model.frame_scores(frames, 64), 1e-5, 1e-5));
  EXPECT_GT(rewards.max().item<double>() - rewards.min().item<double>(), 1e-3);  // the frames differ, and so do their scores
  EXPECT_NE(metrics_cell(run, "train_return_learned"), "nan");
  EXPECT_NE(metrics_cell(run, "eval_return_learned"), "nan");
}

TEST(SimilarityTrain, RoboClipRunRewardsOnlyEachEpisodesLastStep) {
  const std::string dir = models_dir();
  if (dir.empty()) GTEST_SKIP() << kSkipMessage;
  const fs::path run = run_asking_nothing("roboclip", roboclip_run(dir));
  const auto rewards = checkpoint_tensor(run, "buffer", "reward").slice(0, 0, 300);
  const auto not_done = checkpoint_tensor(run, "buffer", "not_done").slice(0, 0, 300).flatten();
  int64_t ends = 0;
  std::set<float> scores;
  for (int64_t i = 0; i < 300; ++i) {
    const float reward = rewards[i].item<float>();
    if (not_done[i].item<float>() == 0) {
      ++ends, scores.insert(reward);
      EXPECT_EQ(i % 50, 49) << "an episode ends at step " << i;
    } else {
      EXPECT_EQ(reward, 0.0f) << "step " << i << " is not an episode's last";
    }
  }
  EXPECT_EQ(ends, 6);
  EXPECT_EQ(scores.size(), 6u);  // each episode's own frames, its own score
  EXPECT_NE(metrics_cell(run, "train_return_learned"), "nan");
}

// The presets set the method, the paper's descriptions (appendix tables "Task descriptions for
// CLIP Score / RoboCLIP") and a model folder; the config reads only model.yaml, so one suffices here.
TEST(SimilarityTrain, PresetsCarryThePapersDescriptions) {
  const std::map<std::string, std::map<std::string, std::string>> descriptions = {
      {"clip-score",
       {{"sweep-into", "The green cube is in the hole."}, {"drawer-open", "The drawer is opened."},
        {"soccer", "The soccer ball is in the goal."}}},
      {"roboclip",
       {{"sweep-into", "robot sweeping the green cube into the hole on the table"},
        {"drawer-open", "robot opening green drawer"}, {"soccer", "robot pushing the soccer ball into the goal"}}}};
  for (const auto& [method, tasks] : descriptions) {
    const bool clip = method == "clip-score";
    const fs::path dir = scratch("preset-model-" + method);
    fs::create_directories(dir);
    std::ofstream(dir / "model.yaml") << "name: t\ninput_size: 16\nmean: [0, 0, 0]\nstd: [1, 1, 1]\nembed_dim: 8\n"
                                      << (clip ? "" : "clip_frames: 4\n");
    for (const auto& [task, description] : tasks) {
      const std::string preset = std::string(ERLVLM_SOURCE_DIR) + "/configs/" + method + "/" + task + ".yaml";
      const Config c = resolve_train_config({preset}, {(clip ? "clip" : "roboclip") + std::string(".model_dir=") + dir.string()});
      EXPECT_EQ(c.get_string("method"), method) << preset;
      EXPECT_EQ(c.get_string("task"), task) << preset;
      EXPECT_EQ(c.get_string("task_description"), description) << preset;
      // As shipped, the preset points at the folder its comment's export command writes.
      std::string message;
      try {
        resolve_train_config({preset}, {});
      } catch (const Error& e) {
        message = e.what();
      }
      EXPECT_NE(message.find(std::string("models/") + (clip ? "clip-" : "roboclip-") + task + ": no such folder"),
                std::string::npos)
          << message;
    }
  }
}

TEST(SimilarityTrain, ABadModelFolderIsOneLineBeforeTheRunStarts) {
  const std::string dir = models_dir();
  if (dir.empty()) GTEST_SKIP() << kSkipMessage;
  auto error_of = [](const std::vector<std::string>& overrides) -> std::string {
    try {
      resolve_train_config({}, overrides);
    } catch (const Error& e) {
      return e.what();
    }
    return "no error";
  };
  auto expect = [](const std::string& message, const std::string& part) {
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    EXPECT_NE(message.find(part), std::string::npos) << message;
  };
  expect(error_of(tiny({"method=clip-score"})), "method=clip-score needs clip.model_dir=DIR");
  expect(error_of(tiny({"method=roboclip"})), "method=roboclip needs roboclip.model_dir=DIR");
  expect(error_of(tiny({"method=clip-score", "clip.model_dir=" + dir + "/bad_no_mean"})), "bad_no_mean/model.yaml: mean");
  expect(error_of(tiny({"method=clip-score", "clip.model_dir=" + dir + "/video"})), "video/model.yaml: clip_frames");
  expect(error_of(tiny({"method=roboclip", "roboclip.model_dir=" + dir + "/image"})), "image/model.yaml: clip_frames: missing");
  expect(error_of(tiny({"method=clip-score", "clip.model_dir=" + dir + "/image", "task_description=open the drawer"})),
         "embeds \"The green cube is in the hole.\", not task_description \"open the drawer\"");
  auto clip = clip_run(dir);
  clip.push_back("reward_normalize=rated");
  expect(error_of(clip), "reward_normalize=rated with method=clip-score");
  auto robo = roboclip_run(dir);
  robo.push_back("reward_normalize=buffer");
  expect(error_of(robo), "never relabelled");
  // The TorchScript files load as the loop is built: a bad one fails the run, before any step.
  auto bad = clip_run(dir);
  bad.push_back("clip.model_dir=" + dir + "/bad_embed_dim");
  const fs::path run = scratch("bad-model");
  std::string message;
  try {
    train(run, bad);
  } catch (const Error& e) {
    message = e.what();
  }
  expect(message, "bad_embed_dim/text_embedding.pt: 7 values, model.yaml embed_dim is 8");
}

}  // namespace
}  // namespace erlvlm::train
