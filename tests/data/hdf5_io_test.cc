// robomimic-layout HDF5: round trips, files h5py wrote in robomimic's layout, bad input, atomic writes.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include "../common/scratch_dir.h"
#include "erlvlm/core/error.h"
#include "erlvlm/data/demonstrations.h"

namespace erlvlm::data {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using nlohmann::json;

// A demo with every kind of array; values depend on `seed` so demos differ.
Demo make_demo(const std::string& name, int steps, int seed) {
  Demo d;
  d.name = name;
  d.action_dim = 4;
  for (int i = 0; i < steps * 4; ++i) d.actions.push_back(0.25f * i - seed);
  for (int t = 0; t < steps; ++t) {
    d.rewards.push_back(0.5f * t + seed);
    d.dones.push_back(t == steps - 1);
  }
  d.sim_states.dim = 3;
  for (int i = 0; i < steps * 3; ++i) d.sim_states.values.push_back(0.1 * i + 1e-12 * seed);  // needs float64
  d.state_obs["state"].dim = 2;
  for (int i = 0; i < steps * 2; ++i) d.state_obs["state"].values.push_back(-1.5f * i);
  ImageArray& image = d.image_obs[kImageKey];
  image.height = 5;
  image.width = 7;
  for (int i = 0; i < steps * 5 * 7 * 3; ++i) image.pixels.push_back(static_cast<uint8_t>((i * 7 + seed) % 256));
  for (int t = 0; t < steps; ++t) d.per_step[kProgressKey].values.push_back(0.01f * t);
  d.attributes = {{"kind", "expert"}, {"success", seed % 2 == 0}, {"stop_step", -3}};
  return d;
}

Dataset make_dataset() {
  Dataset ds;
  ds.env_args = {{"env_name", "drawer-open"}, {"type", "erlvlm-metaworld"}, {"env_kwargs", {{"image_size", 5}}}};
  ds.attributes = {{"noise", 0.3},
                   {"episodes", 3},
                   {"big", std::numeric_limits<uint64_t>::max()},
                   {"policy", "expert"},
                   {"flag", false},
                   {"fractions", {0.2, 0.2}},
                   {"nested", {{"a", 1}}}};
  for (int i = 0; i < 3; ++i) ds.demos.push_back(make_demo(demo_name(i), 3 + i, i));
  return ds;
}

void expect_equal(const Demo& a, const Demo& b) {
  EXPECT_EQ(a.name, b.name);
  EXPECT_EQ(a.action_dim, b.action_dim);
  EXPECT_EQ(a.actions, b.actions);
  EXPECT_EQ(a.rewards, b.rewards);
  EXPECT_EQ(a.dones, b.dones);
  EXPECT_EQ(a.sim_states, b.sim_states);
  EXPECT_EQ(a.state_obs, b.state_obs);
  EXPECT_EQ(a.image_obs, b.image_obs);
  EXPECT_EQ(a.per_step, b.per_step);
  EXPECT_EQ(a.attributes, b.attributes) << a.attributes.dump() << " vs " << b.attributes.dump();
}

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::vector<std::string> files_in(const std::string& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

// The message read_hdf5 throws for `path`, or "" when it reads.
std::string read_error(const std::string& path, const ReadOptions& options = {}) {
  try {
    read_hdf5(path, options);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

std::string write_error(const Dataset& ds, const std::string& path) {
  try {
    write_hdf5(ds, path);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(Hdf5, RoundTripKeepsEveryArrayAndAttribute) {
  const std::string dir = testing::scratch_dir("hdf5_round_trip");
  const Dataset ds = make_dataset();
  for (int level : {0, 1}) {
    const std::string path = dir + "/demos" + std::to_string(level) + ".hdf5";
    write_hdf5(ds, path, WriteOptions{level});
    const Dataset back = read_hdf5(path);
    EXPECT_EQ(back.env_args, ds.env_args);
    EXPECT_EQ(back.attributes, ds.attributes) << back.attributes.dump();
    EXPECT_EQ(back.total_steps(), 3 + 4 + 5);
    ASSERT_EQ(back.demos.size(), 3u);
    for (size_t i = 0; i < 3; ++i) expect_equal(back.demos[i], ds.demos[i]);
    EXPECT_TRUE(back.demos[0].attributes["success"].is_boolean());
  }
  EXPECT_EQ(files_in(dir), (std::vector<std::string>{"demos0.hdf5", "demos1.hdf5"}));
}

TEST(Hdf5, ReadOptionsLoadOnlyWhatIsAsked) {
  const std::string path = testing::scratch_dir("hdf5_options") + "/demos.hdf5";
  write_hdf5(make_dataset(), path);
  ReadOptions options;
  options.obs_keys = {"state"};
  options.sim_states = false;
  options.per_step = false;
  const Dataset back = read_hdf5(path, options);
  const Demo& d = back.demos[1];
  EXPECT_TRUE(d.image_obs.empty());
  EXPECT_EQ(d.state_obs.count("state"), 1u);
  EXPECT_TRUE(d.sim_states.values.empty());
  EXPECT_TRUE(d.per_step.empty());
  EXPECT_EQ(d.actions, make_dataset().demos[1].actions);

  options.obs_keys = {"depth"};
  const std::string message = read_error(path, options);
  EXPECT_THAT(message, HasSubstr(path + ": /data/demo_0/obs/depth: no such obs key"));
  EXPECT_THAT(message, HasSubstr("image, state"));
}

TEST(Hdf5, DemosComeBackInNumericOrder) {
  const std::string path = testing::scratch_dir("hdf5_order") + "/demos.hdf5";
  Dataset ds = make_dataset();
  ds.demos[0].name = "demo_10";
  ds.demos[1].name = "demo_9";
  ds.demos[2].name = "demo_2";
  write_hdf5(ds, path);
  const Dataset back = read_hdf5(path);
  ASSERT_EQ(back.demos.size(), 3u);
  EXPECT_EQ(back.demos[0].name, "demo_2");
  EXPECT_EQ(back.demos[1].name, "demo_9");
  EXPECT_EQ(back.demos[2].name, "demo_10");
  expect_equal(back.demos[2], ds.demos[0]);
}

// Runs the h5py fixture script into `dir`; fails the test (not skips) without h5py.
void write_fixtures(const std::string& dir) {
  const std::string script = std::string(ERLVLM_SOURCE_DIR) + "/tests/data/write_fixtures.py";
  const std::string command = "/usr/bin/python3 '" + script + "' '" + dir + "'";
  const int status = std::system(command.c_str());
  ASSERT_EQ(status, 0) << command << " failed; the fixtures need Debian's python3-h5py (scripts/setup.sh)";
}

TEST(Hdf5, ReadsRobomimicFileWrittenByH5py) {
  const std::string dir = testing::scratch_dir("hdf5_h5py");
  ASSERT_NO_FATAL_FAILURE(write_fixtures(dir));
  const std::string path = dir + "/robomimic.hdf5";
  const Dataset ds = read_hdf5(path);
  EXPECT_EQ(ds.env_args["env_name"], "Lift");
  EXPECT_EQ(ds.env_args["env_kwargs"]["control_freq"], 20);
  EXPECT_EQ(ds.attributes["count"], 7);
  EXPECT_EQ(ds.attributes["ratio"], 0.25);
  EXPECT_EQ(ds.attributes["flag"], true);
  EXPECT_EQ(ds.attributes["note"], "made by h5py");
  EXPECT_EQ(ds.attributes["sizes"], json::array({1, 2, 3}));
  EXPECT_FALSE(ds.attributes.contains("total"));

  const std::vector<std::pair<std::string, int>> expected = {
      {"demo_0", 3}, {"demo_1", 4}, {"demo_2", 5}, {"demo_9", 6}, {"demo_10", 7}};
  ASSERT_EQ(ds.demos.size(), expected.size());
  for (size_t i = 0; i < expected.size(); ++i) {
    const Demo& d = ds.demos[i];
    const int number = std::stoi(expected[i].first.substr(5));
    const int steps = expected[i].second;
    SCOPED_TRACE(d.name);
    EXPECT_EQ(d.name, expected[i].first);
    ASSERT_EQ(d.steps(), steps);
    ASSERT_EQ(d.action_dim, 7);
    for (int t = 0; t < steps; ++t)
      for (int a = 0; a < 7; ++a) EXPECT_FLOAT_EQ(d.actions[t * 7 + a], 100.0f * number + t + a / 10.0f);
    EXPECT_FLOAT_EQ(d.rewards.back(), 1.0f);
    std::vector<uint8_t> dones(steps, 0);
    dones.back() = 1;
    EXPECT_EQ(d.dones, dones);  // int64 on disk
    ASSERT_EQ(d.sim_states.dim, 5);
    EXPECT_EQ(d.sim_states.values[7], 7.123456789012);  // float64 kept exactly
    EXPECT_EQ(d.attributes["model_file"], "<mujoco model='" + d.name + "'/>");

    ASSERT_EQ(d.image_obs.size(), 1u);
    const ImageArray& image = d.image_obs.at("agentview_image");
    EXPECT_EQ(image.height, 6);
    EXPECT_EQ(image.width, 8);
    ASSERT_EQ(image.rows(), steps);
    EXPECT_EQ(image.pixels[300], 300 % 251);
    ASSERT_EQ(d.state_obs.size(), 3u);  // next_obs is not read
    EXPECT_EQ(d.state_obs.at("robot0_eef_pos").dim, 3);
    EXPECT_FLOAT_EQ(d.state_obs.at("robot0_eef_pos").values[0], 0.5f + number);  // float64 on disk
    EXPECT_EQ(d.state_obs.at("object").dim, 10);
    EXPECT_EQ(d.state_obs.at("gripper_width").dim, 1);  // rank 1 on disk
    EXPECT_FLOAT_EQ(d.state_obs.at("gripper_width").values.back(), steps - 1.0f);
    ASSERT_EQ(d.per_step.size(), 1u);
    EXPECT_FLOAT_EQ(d.per_step.at("interventions").values[1], 1.0f);
  }
}

// Minari's layout (episode_N at the root, observations and infos one row longer than actions):
// read as demos, each obs row the observation before its action, each per-step value the info
// after its step; it writes back as a robomimic file.
TEST(Hdf5, ReadsMinariEpisodesWrittenByH5py) {
  const std::string dir = testing::scratch_dir("hdf5_minari");
  ASSERT_NO_FATAL_FAILURE(write_fixtures(dir));
  const Dataset ds = read_hdf5(dir + "/minari.hdf5");
  EXPECT_EQ(ds.env_args["env_name"], "drawer-open-v2");
  EXPECT_EQ(ds.attributes["total_episodes"], 3);
  EXPECT_EQ(ds.attributes["dataset_id"], "drawer-open/teleop-v0");
  const std::vector<std::pair<int, int>> expected = {{0, 3}, {1, 5}, {10, 4}};
  ASSERT_EQ(ds.demos.size(), expected.size());
  for (size_t i = 0; i < expected.size(); ++i) {
    const auto [episode, steps] = expected[i];
    const Demo& d = ds.demos[i];
    SCOPED_TRACE(d.name);
    EXPECT_EQ(d.name, "demo_" + std::to_string(episode));
    ASSERT_EQ(d.steps(), steps);
    EXPECT_EQ(d.action_dim, 4);
    EXPECT_FLOAT_EQ(d.actions[4 * (steps - 1) + 3], 100.0f * episode + (steps - 1) + 0.3f);
    EXPECT_FLOAT_EQ(d.rewards.back(), (steps - 1) / 10.0f);
    std::vector<uint8_t> dones(steps, 0);
    dones.back() = 1;  // a termination (episode 0) or a truncation (the others)
    EXPECT_EQ(d.dones, dones);
    const ImageArray& pixels = d.image_obs.at("pixels");
    ASSERT_EQ(pixels.rows(), steps);  // the last observation dropped
    EXPECT_EQ(pixels.pixels.back(), static_cast<uint8_t>(steps - 1 + 10 * episode));
    const FloatArray& state = d.state_obs.at("state");
    ASSERT_EQ(state.rows(), steps);
    EXPECT_FLOAT_EQ(state.values[0], 1000.0f * episode);
    // Infos: the row after each step; the string array is not a per-step value.
    ASSERT_EQ(d.per_step.size(), 2u);
    const auto& success = d.per_step.at("success").values;
    ASSERT_EQ(success.size(), static_cast<size_t>(steps));
    EXPECT_EQ(success.back(), episode != 1 ? 1.0f : 0.0f);
    EXPECT_EQ(success.front(), 0.0f);
    EXPECT_FLOAT_EQ(d.per_step.at("progress").values.front(), 1.0f / steps);
  }
  // Only the asked key; a plain observation array is obs key "state".
  ReadOptions state_only;
  state_only.obs_keys = {"state"};
  EXPECT_TRUE(read_hdf5(dir + "/minari.hdf5", state_only).demos[0].image_obs.empty());
  const Dataset plain = read_hdf5(dir + "/minari_plain.hdf5");
  EXPECT_EQ(plain.demos[2].state_obs.at("state").rows(), 4);
  EXPECT_EQ(plain.demos[2].state_obs.at("state").dim, 5);
  // Bad input names the file and the array.
  const std::string e = read_error(dir + "/bad_minari.hdf5");
  EXPECT_EQ(e, dir + "/bad_minari.hdf5: /episode_1/observations/state: must have 6 rows (one per step and the last), got 5 x 5 float64");
  // Written back, it is a robomimic file with the same demos.
  write_hdf5(ds, dir + "/as_robomimic.hdf5");
  const Dataset back = read_hdf5(dir + "/as_robomimic.hdf5");
  ASSERT_EQ(back.demos.size(), 3u);
  expect_equal(back.demos[1], ds.demos[1]);
}

struct BadCase {
  const char* file;     // bad_<file>.hdf5
  const char* where;    // the HDF5 path the message names
  const char* message;  // and part of what it says
};

class Hdf5BadInput : public ::testing::TestWithParam<BadCase> {};

TEST_P(Hdf5BadInput, OneLineNamingFileAndPath) {
  // A folder per case: CTest runs the cases side by side in separate processes.
  const std::string dir = testing::scratch_dir(std::string("hdf5_bad_") + GetParam().file);
  ASSERT_NO_FATAL_FAILURE(write_fixtures(dir));
  const std::string path = dir + "/bad_" + GetParam().file + ".hdf5";
  ASSERT_TRUE(fs::exists(path)) << "the fixture script did not write " << path;
  const std::string message = read_error(path);
  EXPECT_THAT(message, HasSubstr(path + ": " + GetParam().where + ": "));
  EXPECT_THAT(message, HasSubstr(GetParam().message));
  EXPECT_EQ(message.find('\n'), std::string::npos) << message;
}

INSTANTIATE_TEST_SUITE_P(
    Cases, Hdf5BadInput,
    ::testing::Values(BadCase{"no_data", "/data", "no such group"},
                      BadCase{"no_actions", "/data/demo_3", "no actions"},
                      BadCase{"empty", "/data/demo_3", "length 0"},
                      BadCase{"short_rewards", "/data/demo_3/rewards", "3 rows, but actions has 4"},
                      BadCase{"image_float", "/data/demo_3/obs/agentview_image", "must be T x H x W x 3 uint8, got 4 x 6 x 8 x 3 float32"},
                      BadCase{"image_rgba", "/data/demo_3/obs/agentview_image", "got 4 x 6 x 8 x 4 uint8"},
                      BadCase{"image_rank3", "/data/demo_3/obs/agentview_image", "got 4 x 6 x 8 uint8"},
                      BadCase{"nan_action", "/data/demo_3/actions", "NaN at row 2, column 5"},
                      BadCase{"inf_state", "/data/demo_3/states", "infinite value at row 0"},
                      BadCase{"num_samples", "/data/demo_3", "num_samples is 5, but actions has 4 rows"},
                      BadCase{"huge_image", "/data/demo_3/obs/agentview_image", "more than erlvlm reads"}),
    [](const ::testing::TestParamInfo<BadCase>& info) { return std::string(info.param.file); });

TEST(Hdf5, MissingOrNonHdf5FileIsOneLine) {
  const std::string dir = testing::scratch_dir("hdf5_not");
  EXPECT_EQ(read_error(dir + "/none.hdf5"), dir + "/none.hdf5: no such file");
  std::ofstream(dir + "/text.hdf5") << "not hdf5\n";
  EXPECT_EQ(read_error(dir + "/text.hdf5"), dir + "/text.hdf5: not an HDF5 file");
  EXPECT_EQ(read_error(dir), dir + ": a directory, not an HDF5 file");
}

TEST(Hdf5, ValidateNamesTheBadArray) {
  Dataset ds = make_dataset();
  ds.demos[1].state_obs["state"].values.pop_back();
  EXPECT_THAT(write_error(ds, "/nonexistent/x.hdf5"),
              HasSubstr("/nonexistent/x.hdf5: /data/demo_1/obs/state: 7 values are not whole rows of 2"));
  ds = make_dataset();
  ds.demos[2].image_obs[kImageKey].pixels.resize(4 * 5 * 7 * 3);
  EXPECT_THAT(write_error(ds, "x.hdf5"), HasSubstr("x.hdf5: /data/demo_2/obs/image: 4 rows, but actions has 5"));
  ds = make_dataset();
  ds.demos[2].name = "episode_2";
  EXPECT_THAT(write_error(ds, "x.hdf5"), HasSubstr("x.hdf5: /data/episode_2: a demo's name must be demo_N"));
  ds = make_dataset();
  ds.demos[0].attributes["num_samples"] = 3;
  EXPECT_THAT(write_error(ds, "x.hdf5"), HasSubstr("attribute 'num_samples' is set by the format itself"));
  ds = make_dataset();
  ds.demos[0].per_step["obs"] = ds.demos[0].per_step[kProgressKey];
  EXPECT_THAT(write_error(ds, "x.hdf5"), HasSubstr("/data/demo_0/obs: a per-step array may not use this name"));
  ds.demos.clear();
  EXPECT_THAT(write_error(ds, "x.hdf5"), HasSubstr("x.hdf5: /data: no demonstrations"));
  EXPECT_THAT(write_error(make_dataset(), "/nonexistent/x.hdf5"), HasSubstr("the folder /nonexistent does not exist"));
}

TEST(Hdf5, FailedWriteLeavesTheExistingFileAndNoTemporary) {
  const std::string dir = testing::scratch_dir("hdf5_atomic");
  const std::string path = dir + "/demos.hdf5";
  write_hdf5(make_dataset(), path);
  const std::string before = read_bytes(path);
  ASSERT_FALSE(before.empty());

  Dataset bad = make_dataset();
  bad.demos[2].sim_states.values[4] = std::nan("");
  EXPECT_THAT(write_error(bad, path), HasSubstr(path + ": /data/demo_2/states: NaN at row 1, column 1"));
  EXPECT_EQ(read_bytes(path), before);
  EXPECT_EQ(files_in(dir), std::vector<std::string>{"demos.hdf5"});

  // A write that fails inside HDF5, here on a file-size limit as on a full disk, removes its
  // temporary too. In a child process, which alone gets the limit.
  Dataset big = make_dataset();
  big.demos[0].image_obs[kImageKey].height = 500;
  big.demos[0].image_obs[kImageKey].pixels.assign(3 * 500 * 7 * 3, 0);
  big.demos[0].image_obs[kImageKey].pixels[1] = 1;
  int pipe_fds[2];
  ASSERT_EQ(pipe(pipe_fds), 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    close(pipe_fds[0]);
    signal(SIGXFSZ, SIG_IGN);  // a write past the limit fails with EFBIG instead of killing
    const rlimit limit{16 << 10, 16 << 10};
    setrlimit(RLIMIT_FSIZE, &limit);
    const std::string message = write_error(big, path);
    if (write(pipe_fds[1], message.data(), message.size()) < 0) _exit(2);
    _exit(0);
  }
  close(pipe_fds[1]);
  std::string message;
  char buf[512];
  for (ssize_t n; (n = read(pipe_fds[0], buf, sizeof buf)) > 0;) message.append(buf, static_cast<size_t>(n));
  close(pipe_fds[0]);
  int status = 0;
  waitpid(child, &status, 0);
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  EXPECT_THAT(message, HasSubstr(path + ": "));
  EXPECT_EQ(message.find('\n'), std::string::npos) << message;
  EXPECT_EQ(read_bytes(path), before);
  EXPECT_EQ(files_in(dir), std::vector<std::string>{"demos.hdf5"});

  // A successful write replaces the file.
  Dataset other = make_dataset();
  other.demos.pop_back();
  write_hdf5(other, path);
  EXPECT_EQ(read_hdf5(path).demos.size(), 2u);
  EXPECT_EQ(files_in(dir), std::vector<std::string>{"demos.hdf5"});
}

}  // namespace
}  // namespace erlvlm::data
