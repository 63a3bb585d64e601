// erlvlm env collect's library half: kinds in their proportions, the file's layout, re-rendering
// from the stored states, determinism, and argument checks.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>

#include "../common/scratch_dir.h"
#include "erlvlm/core/error.h"
#include "erlvlm/env/env.h"
#include "erlvlm/offline/collect.h"

namespace erlvlm::offline {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

Config tiny_env_config(int max_steps = 200) {
  return Config::resolve(env::env_config_schema(), {},
                         {"task=drawer-open", "init=random", "image_size=32",
                          "max_episode_steps=" + std::to_string(max_steps)});
}

// 6 episodes: 2 expert, 2 partial, 2 failed.
CollectSettings tiny_settings() {
  CollectSettings s;
  s.episodes = 6;
  s.noise = 0.2;
  s.partial_fraction = 1.0 / 3;
  s.failed_fraction = 1.0 / 3;
  s.pause_probability = 0.05;
  s.seed = 7;
  return s;
}

bool can_render() {
  static const bool ok = [] {
    try {
      env::make_env(tiny_env_config())->render();
      return true;
    } catch (const Error&) {
      return false;
    }
  }();
  return ok;
}

#define SKIP_WITHOUT_RENDERING() \
  if (!can_render()) GTEST_SKIP() << "no EGL rendering here"

// The tiny collection, written once for the tests that only read it.
struct Collected {
  std::string path;
  data::Dataset in_memory, on_disk;
};
const Collected& collected() {
  static const Collected c = [] {
    Collected c;
    c.path = testing::scratch_dir("collect_tiny") + "/demos.hdf5";
    c.in_memory = collect_to_file(tiny_env_config(), tiny_settings(), c.path);
    c.on_disk = data::read_hdf5(c.path);
    return c;
  }();
  return c;
}

std::vector<std::string> kinds_of(const data::Dataset& ds) {
  std::vector<std::string> kinds;
  for (const data::Demo& d : ds.demos) kinds.push_back(d.attributes["kind"].get<std::string>());
  return kinds;
}

TEST(Collect, KindsComeInTheRequestedProportions) {
  SKIP_WITHOUT_RENDERING();
  const CollectSummary summary = summarize(collected().on_disk);
  EXPECT_EQ(summary.demos, 6);
  EXPECT_EQ(summary.demos_by_kind, (std::map<std::string, int>{{"expert", 2}, {"failed", 2}, {"partial", 2}}));
  // Expert demos succeed; failed ones (random or heavily noised) do less often.
  EXPECT_EQ(summary.successes_by_kind.at("expert"), 2);
  EXPECT_LT(summary.successes_by_kind.at("failed"), summary.successes_by_kind.at("expert"));
  EXPECT_THAT(summary.describe(), HasSubstr("6 demos: 2 expert (2 succeeded)"));
}

TEST(Collect, FileHoldsTheRobomimicLayoutAndTheSettings) {
  SKIP_WITHOUT_RENDERING();
  const data::Dataset& ds = collected().on_disk;
  EXPECT_EQ(ds.env_args["env_name"], "drawer-open");
  EXPECT_EQ(ds.env_args["type"], kEnvType);
  EXPECT_EQ(ds.env_args["env_kwargs"]["image_size"], 32);
  EXPECT_EQ(ds.env_args["env_kwargs"]["init"], "random");
  EXPECT_EQ(ds.attributes["noise"], 0.2);
  EXPECT_EQ(ds.attributes["seed"], 7);
  EXPECT_EQ(ds.attributes["policy"], "expert");
  EXPECT_EQ(ds.attributes["partial_fraction"], 1.0 / 3);

  const int steps_after_success = tiny_settings().steps_after_success;
  for (const data::Demo& d : ds.demos) {
    SCOPED_TRACE(d.name);
    const int64_t steps = d.steps();
    ASSERT_GT(steps, 0);
    EXPECT_EQ(d.action_dim, 4);
    for (float a : d.actions) EXPECT_TRUE(a >= -1 && a <= 1) << a;  // clipped to the action space
    const data::ImageArray& image = d.image_obs.at(data::kImageKey);
    EXPECT_EQ(image.height, 32);
    EXPECT_EQ(image.width, 32);
    EXPECT_EQ(image.rows(), steps);
    EXPECT_EQ(d.state_obs.at(data::kStateKey).dim, 39);
    EXPECT_EQ(d.sim_states.rows(), steps);
    EXPECT_EQ(d.dones.back(), 1);
    EXPECT_EQ(std::count(d.dones.begin(), d.dones.end(), 1), 1);
    const std::vector<float>& success = d.per_step.at(data::kSuccessKey).values;
    const int first = d.attributes["first_success"];
    EXPECT_EQ(d.attributes["success"], first >= 0);
    if (first >= 0) {
      EXPECT_EQ(success[first], 1.0f);
      EXPECT_EQ(std::count(success.begin(), success.begin() + first, 1.0f), 0);
      // The operator stops steps_after_success steps after the first success.
      EXPECT_EQ(steps, std::min<int64_t>(first + steps_after_success + 1, 200));
    } else {
      EXPECT_EQ(steps, 200);
    }
    EXPECT_EQ(d.per_step.at(data::kProgressKey).rows(), steps);
    if (d.attributes["kind"] == "partial") {
      const int stop = d.attributes["stop_step"];
      EXPECT_GE(stop, 1);
      if (d.attributes["after_stop"] == "zero" && stop < steps)
        for (size_t i = static_cast<size_t>(stop) * 4; i < d.actions.size(); ++i) ASSERT_EQ(d.actions[i], 0.0f);
    }
  }
}

TEST(Collect, StoredStatesReRenderTheStoredFrames) {
  SKIP_WITHOUT_RENDERING();
  const data::Dataset& ds = collected().on_disk;
  auto env = env::make_env(env_config_from_env_args(ds.env_args, collected().path));
  for (const data::Demo& d : {ds.demos.front(), ds.demos.back()}) {
    const data::ImageArray& image = d.image_obs.at(data::kImageKey);
    const size_t frame = 32 * 32 * 3;
    for (int64_t row : {int64_t{0}, d.steps() / 2, d.steps() - 1}) {
      SCOPED_TRACE(d.name + " row " + std::to_string(row));
      const auto begin = d.sim_states.values.begin() + row * d.sim_states.dim;
      env->set_state(std::vector<double>(begin, begin + d.sim_states.dim));
      const Image rendered = env->render();
      ASSERT_EQ(rendered.pixels.size(), frame);
      EXPECT_TRUE(std::equal(rendered.pixels.begin(), rendered.pixels.end(), image.pixels.begin() + row * frame));
    }
  }
}

TEST(Collect, SameSeedSameContentsOtherSeedOtherDemos) {
  SKIP_WITHOUT_RENDERING();
  const std::string dir = testing::scratch_dir("collect_seed");
  CollectSettings s = tiny_settings();
  s.episodes = 3;
  s.partial_fraction = s.failed_fraction = 1.0 / 3;
  const Config config = tiny_env_config(30);
  collect_to_file(config, s, dir + "/a.hdf5");
  collect_to_file(config, s, dir + "/b.hdf5");
  s.seed = 8;
  collect_to_file(config, s, dir + "/c.hdf5");
  const data::Dataset a = data::read_hdf5(dir + "/a.hdf5"), b = data::read_hdf5(dir + "/b.hdf5"),
                      c = data::read_hdf5(dir + "/c.hdf5");
  EXPECT_EQ(kinds_of(a), kinds_of(b));
  for (size_t i = 0; i < a.demos.size(); ++i) {
    EXPECT_EQ(a.demos[i].actions, b.demos[i].actions);
    EXPECT_EQ(a.demos[i].sim_states, b.demos[i].sim_states);
    EXPECT_EQ(a.demos[i].image_obs.at(data::kImageKey), b.demos[i].image_obs.at(data::kImageKey));
    EXPECT_EQ(a.demos[i].attributes, b.demos[i].attributes);
    EXPECT_NE(a.demos[i].actions, c.demos[i].actions);
  }
  // Episodes start in different states (init=random, a reset seed per episode).
  EXPECT_NE(a.demos[0].sim_states.values, a.demos[1].sim_states.values);
}

TEST(Collect, BadArgumentsNameTheOptionAndWriteNothing) {
  const std::string dir = testing::scratch_dir("collect_bad");
  const std::string out = dir + "/demos.hdf5";
  auto error_of = [&](const CollectSettings& s, const std::string& path) {
    try {
      collect_to_file(tiny_env_config(), s, path);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  struct Case {
    void (*edit)(CollectSettings&);
    const char* message;
  };
  const Case cases[] = {
      {[](CollectSettings& s) { s.policy = "human"; }, "--policy must be expert or random, got 'human'"},
      {[](CollectSettings& s) { s.episodes = 0; }, "--episodes must be at least 1, got 0"},
      {[](CollectSettings& s) { s.noise = -0.1; }, "--noise must be a number >= 0, got -0.1"},
      {[](CollectSettings& s) { s.partial_fraction = 1.5; }, "--partial must be in [0, 1], got 1.5"},
      {[](CollectSettings& s) { s.failed_fraction = -0.2; }, "--failed must be in [0, 1], got -0.2"},
      {[](CollectSettings& s) { s.partial_fraction = s.failed_fraction = 0.6; },
       "--partial and --failed must sum to at most 1, got 0.6 + 0.6"},
      {[](CollectSettings& s) { s.pause_probability = 2; }, "--pause-probability must be in [0, 1], got 2"},
  };
  for (const Case& c : cases) {
    CollectSettings s = tiny_settings();
    c.edit(s);
    EXPECT_EQ(error_of(s, out), c.message);
  }
  EXPECT_EQ(error_of(tiny_settings(), dir + "/missing/demos.hdf5"),
            "--out " + dir + "/missing/demos.hdf5: the folder " + dir + "/missing does not exist");
  EXPECT_THAT(error_of(tiny_settings(), dir), HasSubstr("is a folder"));
  EXPECT_TRUE(fs::is_empty(dir));
}

TEST(Collect, EnvArgsRoundTripToTheEnvConfig) {
  const Config config = tiny_env_config(42);
  const Config back = env_config_from_env_args(env_args_from_config(config), "demos.hdf5");
  EXPECT_TRUE(back == config);
  EXPECT_THAT(
      [] {
        try {
          env_config_from_env_args({{"env_name", "Lift"}, {"type", 1}}, "robo.hdf5");
        } catch (const Error& e) {
          return std::string(e.what());
        }
        return std::string();
      }(),
      HasSubstr("robo.hdf5: env_args do not name an erlvlm env"));
}

}  // namespace
}  // namespace erlvlm::offline
