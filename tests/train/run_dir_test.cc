// The run directory's rules: a new run takes only an absent or empty folder, a resume only a
// run, one process at a time; and the report draws any run directory without running code
// from it.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>

#include "../common/error_of.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/train/run_dir.h"
#include "erlvlm/train/train.h"

namespace erlvlm::train {
namespace {
namespace fs = std::filesystem;

fs::path scratch(const std::string& name) {
  fs::path p = fs::path(ERLVLM_BINARY_DIR) / "test_run_dir" / name;
  fs::remove_all(p);
  fs::create_directories(p.parent_path());
  return p;
}

using erlvlm::testing::error_of;

TEST(RunDir, ANewRunTakesAnAbsentOrEmptyFolderOnly) {
  const fs::path absent = scratch("absent");
  { RunDir run = RunDir::create(absent); }
  // Nothing was written into it: the folder it made is gone again.
  EXPECT_FALSE(fs::exists(absent));

  const fs::path empty = scratch("empty");
  fs::create_directories(empty);
  { RunDir run = RunDir::create(empty); }
  EXPECT_TRUE(fs::exists(empty));  // the user's own folder stays

  // A rating dataset (or anything else) is never a run directory.
  const fs::path dataset = scratch("dataset");
  fs::create_directories(dataset);
  write_file_atomic((dataset / "ratings.jsonl").string(), "{\"rating\": 1}\n");
  write_file_atomic((dataset / "dataset.yaml").string(), "num_ratings: 3\n");
  const std::string e = error_of([&] { RunDir::create(dataset); });
  EXPECT_NE(e.find("is not empty and holds no run"), std::string::npos) << e;
  EXPECT_EQ(read_file((dataset / "ratings.jsonl").string()), "{\"rating\": 1}\n");
  EXPECT_NE(error_of([&] { RunDir::resume(dataset); }).find("holds no run"), std::string::npos);

  const fs::path file = scratch("a-file");
  write_file_atomic(file.string(), "x");
  EXPECT_NE(error_of([&] { RunDir::create(file); }).find("not a folder"), std::string::npos);

  const fs::path run = scratch("run");
  fs::create_directories(run);
  write_file_atomic((run / "config.yaml").string(), "seed: 1\n");
  EXPECT_NE(error_of([&] { RunDir::create(run); }).find("already holds a run"), std::string::npos);
}

TEST(RunDir, AFolderThatReceivedAFileStays) {
  const fs::path dir = scratch("kept");
  {
    RunDir run = RunDir::create(dir);
    write_file_atomic(run.config().string(), "seed: 1\n");
  }
  EXPECT_TRUE(fs::exists(dir / "config.yaml"));
}

TEST(RunDir, OneProcessAtATime) {
  const fs::path dir = scratch("locked");
  fs::create_directories(dir);
  write_file_atomic((dir / "config.yaml").string(), "seed: 1\n");
  {
    RunDir first = RunDir::resume(dir);
    const std::string e = error_of([&] { RunDir::resume(dir); });
    EXPECT_NE(e.find("in use by another erlvlm process"), std::string::npos) << e;
    // Another process too (flock's locks belong to the open folder, so a child sees them).
    pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      try {
        RunDir::resume(dir);
      } catch (const Error&) {
        _exit(3);
      }
      _exit(0);
    }
    int status = 0;
    waitpid(pid, &status, 0);
    EXPECT_EQ(WEXITSTATUS(status), 3);
  }
  EXPECT_NO_THROW(RunDir::resume(dir));  // released with its holder
}

TEST(RunDir, TheLatestCheckpointIsLatestOrTheOldOneDuringASwap) {
  const fs::path dir = scratch("checkpoints");
  RunDir run = RunDir::unlocked(dir);
  EXPECT_FALSE(run.has_checkpoint());
  fs::create_directories(dir / "checkpoints/.old");
  write_file_atomic((dir / "checkpoints/.old/state.json").string(), "{}");
  EXPECT_EQ(run.latest_checkpoint(), dir / "checkpoints/.old");
  EXPECT_TRUE(run.has_checkpoint());
  fs::create_directories(dir / "checkpoints/latest");
  EXPECT_EQ(run.latest_checkpoint(), dir / "checkpoints/latest");
  EXPECT_FALSE(run.has_checkpoint());  // latest without its state is not complete
}

TEST(RunDir, TruncateKeepsTheFirstLinesAndMovesTheRest) {
  const fs::path dir = scratch("truncate");
  fs::create_directories(dir);
  write_file_atomic((dir / "r.jsonl").string(), "a\nb\nc\n");
  truncate_lines(dir / "r.jsonl", 1, dir / "rest.jsonl");
  EXPECT_EQ(read_file((dir / "r.jsonl").string()), "a\n");
  EXPECT_EQ(read_file((dir / "rest.jsonl").string()), "b\nc\n");
  write_file_atomic((dir / "m.csv").string(), "step,x\n1,2\n");
  upgrade_csv_header(dir / "m.csv", "step,x,y\n");
  EXPECT_EQ(read_file((dir / "m.csv").string()), "step,x,y\n1,2,\n");
  write_file_atomic((dir / "other.csv").string(), "a,b\n");
  EXPECT_NE(error_of([&] { upgrade_csv_header(dir / "other.csv", "step,x\n"); }).find("other columns"), std::string::npos);
}

// Every character a shell or gnuplot could act on, in every string a run directory gives the
// report: its labels, task and method, and the names of its folder and of the report's.
const std::string kHostile = "`touch PWNED`$(touch PWNED)';touch PWNED;'\"|<>&@x\\n\n\r!{}^_";

fs::path fake_run(const fs::path& dir, const std::string& label) {
  fs::create_directories(dir);
  write_file_atomic((dir / "metrics.csv").string(), "step,eval_success,rated_0,rated_1\n100,0,3,1\n200,1,4,6\n");
  nlohmann::json info{{"task", "sweep-into" + kHostile}, {"method", "erl-vlm" + kHostile}, {"rating_labels", {label, "Good"}}};
  write_file_atomic((dir / "run.json").string(), info.dump());
  write_file_atomic((dir / "expert_reward.csv").string(), "t,progress,learned_reward\n0,0,0.1\n1,1,0.7\n");
  return dir;
}

TEST(Report, NothingInARunDirectoryRunsAsCode) {
  const fs::path root = scratch("hostile");
  fs::create_directories(root);
  const fs::path cwd = fs::current_path();
  fs::current_path(root);  // a PWNED file would land here (or in the folders below)
  const fs::path run = fake_run(root / ("run$(touch PWNED)`touch PWNED`';x'|<y"), "Bad`touch PWNED`" + kHostile);
  const fs::path other = fake_run(root / "plain", "Bad");
  const fs::path out = root / "rep$(touch PWNED)'`touch PWNED`|<x";
  std::vector<std::string> files;
  EXPECT_NO_THROW(files = write_report({run.string(), other.string()}, out.string()));
  fs::current_path(cwd);
  for (const auto& f : files) EXPECT_TRUE(fs::exists(f)) << f;
  EXPECT_TRUE(fs::exists(out / "success_rate.png"));
  EXPECT_TRUE(fs::exists(out / "expert_reward.png"));
  // Paths relative to the working directory, as the README's `erlvlm report runs/quick` gives them.
  fs::current_path(root);
  EXPECT_NO_THROW(write_report({run.filename().string()}, "relative/report"));
  fs::current_path(cwd);
  EXPECT_TRUE(fs::exists(root / "relative/report/success_rate.png"));
  for (const auto& e : fs::recursive_directory_iterator(root)) EXPECT_NE(e.path().filename(), "PWNED") << e.path();
  EXPECT_FALSE(fs::exists("PWNED"));
  EXPECT_FALSE(fs::exists("/tmp/PWNED"));
}

TEST(Report, ARunWithoutEvaluationsOrWithACorruptRunJsonIsOneLine) {
  const fs::path root = scratch("report-bad");
  fs::create_directories(root / "empty");
  write_file_atomic((root / "empty/metrics.csv").string(), "step,eval_success\n");
  std::string e = error_of([&] { write_report({(root / "empty").string()}, (root / "out").string()); });
  EXPECT_NE(e.find("has no evaluation yet"), std::string::npos) << e;
  fake_run(root / "corrupt", "Bad");
  write_file_atomic((root / "corrupt/run.json").string(), "{\"task\": ");
  e = error_of([&] { write_report({(root / "corrupt").string()}, (root / "out").string()); });
  EXPECT_NE(e.find("corrupt/run.json: malformed JSON"), std::string::npos) << e;
  write_file_atomic((root / "corrupt/run.json").string(), "{\"rating_labels\": [1, 2]}");
  e = error_of([&] { write_report({(root / "corrupt").string()}, (root / "out").string()); });
  EXPECT_NE(e.find("rating_labels"), std::string::npos) << e;
}

}  // namespace
}  // namespace erlvlm::train
