// Runs the real `erlvlm reward ...` program as a user would.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <unistd.h>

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

}  // namespace
}  // namespace erlvlm
