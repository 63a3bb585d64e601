// Runs the real `erlvlm reward ...` program as a user would.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <unistd.h>

#include "erlvlm/core/system.h"
#include "erlvlm/reward/example_dataset.h"
#include "test_util.h"

namespace erlvlm {
namespace {
namespace fs = std::filesystem;
using erlvlm::testing::scratch_dir;

struct Result {
  int code;
  std::string out, err;
};

Result run(const std::string& args) {
  // CTest runs tests in parallel processes: each needs its own capture files.
  auto dir = fs::temp_directory_path();
  std::string tag = std::to_string(::getpid());
  std::string out = (dir / ("erlvlm_cli_out_" + tag)).string();
  std::string err = (dir / ("erlvlm_cli_err_" + tag)).string();
  std::string cmd = std::string(ERLVLM_BINARY_DIR) + "/apps/erlvlm " + args + " >" + out + " 2>" + err;
  int status = std::system(cmd.c_str());
  auto slurp = [](const std::string& p) {
    std::ifstream in(p);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
  };
  return {WEXITSTATUS(status), slurp(out), slurp(err)};
}

std::string example(const std::string& name, int64_t count) {
  auto dir = scratch_dir(name);
  reward::ExampleDatasetOptions o;
  o.count = count;
  o.image_size = 48;
  reward::write_example_dataset(dir, o);
  return dir;
}

TEST(RewardCli, FitWritesAModelAndPredictReadsIt) {
  auto data = example("cli_fit", 60);
  auto model = scratch_dir("cli_model") + "/model";
  auto r = run("reward fit --data " + data + " --out " + model + " image_size=48 epochs=2 --quiet");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("Bad"), std::string::npos) << r.out;  // per-class summary
  EXPECT_NE(r.out.find("training accuracy"), std::string::npos) << r.out;
  EXPECT_TRUE(fs::exists(model + "/model.yaml"));
  EXPECT_TRUE(fs::exists(model + "/config.yaml"));
  EXPECT_TRUE(fs::exists(model + "/fit_summary.json"));

  auto p = run("reward predict --model " + model + " --data " + data);
  ASSERT_EQ(p.code, 0) << p.err;
  std::istringstream lines(p.out);
  std::string header, line;
  std::getline(lines, header);
  EXPECT_EQ(header, "image,member_0,member_1,member_2,mean");
  int rows = 0;
  while (std::getline(lines, line)) ++rows;
  EXPECT_EQ(rows, 60);

  auto again = run("reward fit --data " + data + " --out " + model + " image_size=48 epochs=1 --quiet");
  EXPECT_EQ(again.code, 2);
  EXPECT_NE(again.err.find("already holds a model"), std::string::npos) << again.err;
}

TEST(RewardCli, BadInputStopsWithOneLineAndWritesNoModel) {
  auto data = example("cli_bad", 20);
  std::ofstream(data + "/ratings.jsonl", std::ios::app) << "{\"frames\": [\"images/000001.png\"], \"rating\": 7}\n";
  auto model = scratch_dir("cli_bad_model") + "/model";
  auto r = run("reward fit --data " + data + " --out " + model + " image_size=48 --quiet");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("ratings.jsonl:21: rating 7 outside 0..2"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_FALSE(fs::exists(model));

  auto good = example("cli_unknown", 20);
  auto u = run("reward fit --data " + good + " --out " + model + " reward_los=ce --quiet");
  EXPECT_EQ(u.code, 2);
  EXPECT_NE(u.err.find("unknown config key 'reward_los'"), std::string::npos) << u.err;
  EXPECT_FALSE(fs::exists(model));

  auto t = run("reward fit --data " + good + " --out " + model + " epochs=many --quiet");
  EXPECT_EQ(t.code, 2);
  EXPECT_NE(t.err.find("'epochs' expects a int"), std::string::npos) << t.err;

  fs::remove(good + "/images/000003.png");
  auto m = run("reward fit --data " + good + " --out " + model + " image_size=48 --quiet");
  EXPECT_EQ(m.code, 2);
  EXPECT_NE(m.err.find("000003.png"), std::string::npos) << m.err;
  EXPECT_FALSE(fs::exists(model));
}

// --version names the kernel level; ERLVLM_CPU_LEVEL lowers it (so each path can be tested on
// one machine) and an unknown level is one line.
TEST(Cli, VersionNamesTheCpuLevelThatTheEnvironmentMayLower) {
  const CpuLevel here = cpu_level();  // decided now, before this process's environment changes
  auto v = run("--version");
  EXPECT_EQ(v.code, 0) << v.err;
  EXPECT_NE(v.out.find("erlvlm 0."), std::string::npos) << v.out;
  EXPECT_NE(v.out.find(std::string("cpu: ") + cpu_level_name(here)), std::string::npos) << v.out;
  setenv("ERLVLM_CPU_LEVEL", "baseline", 1);
  auto low = run("--version");
  setenv("ERLVLM_CPU_LEVEL", "avx9000", 1);
  auto bad = run("--version");
  unsetenv("ERLVLM_CPU_LEVEL");
  EXPECT_NE(low.out.find("cpu: baseline (reward inference fp32, no bf16"), std::string::npos) << low.out;
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.err.find("ERLVLM_CPU_LEVEL=avx9000"), std::string::npos) << bad.err;
  EXPECT_EQ(std::count(bad.err.begin(), bad.err.end(), '\n'), 1) << bad.err;
}

// Frames outside the dataset folder are read only when the user says so.
TEST(RewardCli, FramesOutsideTheDatasetNeedAFlag) {
  auto data = example("cli_outside", 30);
  const std::string elsewhere = scratch_dir("cli_outside_frames");
  fs::copy_file(data + "/images/000001.png", elsewhere + "/far.png");
  std::ofstream(data + "/ratings.jsonl", std::ios::app)
      << "{\"frames\": [\"../erlvlm_test_cli_outside_frames/far.png\"], \"rating\": 2}\n";
  const std::string model = scratch_dir("cli_outside_model") + "/model";
  auto r = run("reward fit --data " + data + " --out " + model + " image_size=48 epochs=1 --quiet");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--allow-outside-paths"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(model));
  auto allowed = run("reward fit --data " + data + " --out " + model + " image_size=48 epochs=1 --quiet --allow-outside-paths");
  EXPECT_EQ(allowed.code, 0) << allowed.err;
  EXPECT_TRUE(fs::exists(model + "/model.yaml"));
}

// --out never removes what it did not write: a folder of the user's, the dataset itself, the
// working directory, a folder named like the fit's scratch.
TEST(RewardCli, FitOutNeverDeletesTheUsersFiles) {
  auto data = example("cli_out_data", 30);
  const std::string root = scratch_dir("cli_out");
  const std::string fit = " image_size=48 epochs=1 --quiet";
  auto refused = [&](const std::string& out, const std::string& needle) {
    auto r = run("reward fit --data " + data + " --out " + out + fit);
    EXPECT_EQ(r.code, 2) << out;
    EXPECT_NE(r.err.find(needle), std::string::npos) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  };
  fs::create_directories(root + "/important");
  std::ofstream(root + "/important/thesis.txt") << "x";
  refused(root + "/important", "is not empty and holds no model");
  EXPECT_TRUE(fs::exists(root + "/important/thesis.txt"));
  refused(data, "holds the dataset");
  refused(root + "/..", "holds the dataset");  // a folder above the dataset
  EXPECT_TRUE(fs::exists(data + "/ratings.jsonl"));
  fs::create_directories(root + "/m.partial");
  std::ofstream(root + "/m.partial/mine.txt") << "x";

  // A trailing separator names the same folder; the model lands there, the user's m.partial stays.
  auto r = run("reward fit --data " + data + " --out " + root + "/m/" + fit);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(fs::exists(root + "/m/model.yaml"));
  EXPECT_TRUE(fs::exists(root + "/m.partial/mine.txt"));
  // An empty folder takes a model; a model is replaced only with --force.
  fs::create_directories(root + "/empty");
  ASSERT_EQ(run("reward fit --data " + data + " --out " + root + "/empty" + fit).code, 0);
  EXPECT_TRUE(fs::exists(root + "/empty/model.yaml"));
  refused(root + "/m", "already holds a model");
  const auto before = fs::last_write_time(root + "/m/model.yaml");
  auto forced = run("reward fit --data " + data + " --out " + root + "/m --force" + fit);
  ASSERT_EQ(forced.code, 0) << forced.err;
  EXPECT_TRUE(fs::exists(root + "/m/model.yaml"));
  EXPECT_GE(fs::last_write_time(root + "/m/model.yaml"), before);
  for (const auto& e : fs::directory_iterator(root))  // no scratch or old model left beside it
    EXPECT_EQ(e.path().filename().string().find("m.partial-"), std::string::npos) << e.path();
}

}  // namespace
}  // namespace erlvlm
