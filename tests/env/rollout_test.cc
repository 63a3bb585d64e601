// The --record layout that the teacher and reward modules read.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "env_test_util.h"
#include "erlvlm/core/error.h"
#include "erlvlm/env/rollout.h"
#include "render/renderer.h"

namespace erlvlm::env::testing {
namespace {

namespace fs = std::filesystem;

std::vector<nlohmann::json> read_jsonl(const fs::path& path) {
  std::ifstream in(path);
  std::vector<nlohmann::json> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(nlohmann::json::parse(line));
  return lines;
}

TEST(Rollout, RecordWritesFramesAndIndexes) {
  if (!rendering_available()) GTEST_SKIP() << "no EGL";
  const fs::path dir = fs::temp_directory_path() / "erlvlm_rollout_test";
  fs::remove_all(dir);
  auto env = make_test_env({"drawer-open", "builtin"}, {"max_episode_steps=3", "image_size=32"});
  RolloutOptions options;
  options.episodes = 2;
  options.record_dir = dir.string();
  const RolloutSummary summary = run_rollouts(*env, options);
  ASSERT_EQ(summary.episodes.size(), 2u);

  for (int episode = 0; episode < 2; ++episode)
    for (int frame = 0; frame <= 3; ++frame) {
      char name[64];
      std::snprintf(name, sizeof name, "episode_%03d/frame_%04d.png", episode, frame);
      EXPECT_TRUE(fs::is_regular_file(dir / name)) << name;
    }
  const auto index = read_jsonl(dir / "index.jsonl");
  ASSERT_EQ(index.size(), 6u);
  EXPECT_EQ(index[0]["episode"], 0);
  EXPECT_EQ(index[0]["step"], 1);
  EXPECT_EQ(index[0]["frames"][0], "episode_000/frame_0001.png");
  EXPECT_EQ(index[0]["action"].size(), 4u);
  EXPECT_TRUE(index[0]["reward"].is_number());
  EXPECT_TRUE(index[0]["progress"].is_number());
  EXPECT_TRUE(index[0]["success"].is_boolean());
  EXPECT_EQ(index[5]["episode"], 1);
  EXPECT_EQ(index[5]["frames"][0], "episode_001/frame_0003.png");

  const auto episodes = read_jsonl(dir / "episodes.jsonl");
  ASSERT_EQ(episodes.size(), 2u);
  EXPECT_EQ(episodes[1]["episode"], 1);
  EXPECT_EQ(episodes[1]["length"], 3);
  EXPECT_NEAR(episodes[0]["return"].get<double>(), summary.episodes[0].episode_return, 1e-9);
  EXPECT_TRUE(episodes[0]["success"].is_boolean());
  fs::remove_all(dir);
}

TEST(Rollout, BadOptionsAreErrors) {
  auto env = make_test_env({"soccer", "builtin"});
  RolloutOptions options;
  options.episodes = 0;
  EXPECT_THROW(run_rollouts(*env, options), Error);
  EXPECT_THROW(parse_policy("greedy"), Error);
  EXPECT_EQ(parse_policy("random"), Policy::Random);
}

}  // namespace
}  // namespace erlvlm::env::testing
