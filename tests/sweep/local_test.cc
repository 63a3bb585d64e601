// The local backend end to end on tiny real training runs: a sweep killed in the middle of a
// run, then run again, skips the finished run and resumes the killed one.
#include <gtest/gtest.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <unistd.h>

#include <chrono>
#include <thread>

#include "erlvlm/sweep/sweep.h"
#include "sweep_testing.h"

namespace erlvlm::sweep {
namespace {
namespace fs = std::filesystem;
using testing::erlvlm_binary;
using testing::lines_of;
using testing::scratch;

// Waits until no process holds the run directory's lock: SIGKILL lands asynchronously, and the
// killed group's train process (a child of the sweep, not of the test) may still be exiting.
bool wait_until_unlocked(const fs::path& dir, std::chrono::seconds limit) {
  for (const auto deadline = std::chrono::steady_clock::now() + limit; std::chrono::steady_clock::now() < deadline;) {
    const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (fd < 0) return false;
    const bool free = ::flock(fd, LOCK_SH | LOCK_NB) == 0;
    ::close(fd);
    if (free) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return false;
}

std::string last_step(const fs::path& run) {
  const auto rows = lines_of(run / "metrics.csv");
  return rows.size() < 2 ? "" : rows.back().substr(0, rows.back().find(','));
}

TEST(SweepLocal, ARerunSkipsFinishedRunsAndResumesAKilledOne) {
  const auto [dir, grid, out, preset] = testing::tiny_sweep("local-kill");
  const auto first = out / "tiny__seed=1", second = out / "tiny__seed=2";

  // One run at a time; the sweep and its runs in a process group of their own, killed together
  // once the second run has its first checkpoint.
  const pid_t pid = fork();
  if (pid == 0) {
    setpgid(0, 0);
    freopen("/dev/null", "w", stdout);
    execl(erlvlm_binary().c_str(), erlvlm_binary().c_str(), "sweep", "--grid", grid.c_str(), "--out", out.c_str(),
          "--jobs", "1", static_cast<char*>(nullptr));
    _exit(127);
  }
  ASSERT_GT(pid, 0);
  setpgid(pid, pid);
  int status = 0;
  bool exited = false;
  for (auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(300);
       std::chrono::steady_clock::now() < deadline;) {
    if (waitpid(pid, &status, WNOHANG) == pid) {
      exited = true;
      break;
    }
    if (fs::exists(second / "checkpoints/latest/state.json")) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_FALSE(exited) << "the sweep ended before it could be killed (exit " << WEXITSTATUS(status) << ")";
  kill(-pid, SIGKILL);
  waitpid(pid, &status, 0);
  ASSERT_TRUE(wait_until_unlocked(second, std::chrono::seconds(60))) << "the killed run's process still holds its lock";
  ASSERT_EQ(last_step(first), "300");
  ASSERT_NE(last_step(second), "300") << "the second run finished before it was killed";

  const auto st = testing::run(erlvlm_binary() + " sweep status " + out.string(), dir);
  ASSERT_EQ(st.code, 0) << st.err;
  const auto row_of = [&](const std::string& name) {
    const size_t at = st.out.find(name + " ");
    return at == std::string::npos ? std::string() : st.out.substr(at, st.out.find('\n', at) - at);
  };
  EXPECT_NE(row_of("tiny__seed=1").find("done"), std::string::npos) << st.out;
  EXPECT_NE(row_of("tiny__seed=1").find("step 300/300"), std::string::npos) << st.out;
  EXPECT_NE(row_of("tiny__seed=2").find("killed-resumable"), std::string::npos) << st.out;

  const auto finished_metrics = fs::last_write_time(first / "metrics.csv");
  const auto killed_ratings = lines_of(second / "ratings.jsonl");
  const auto again = testing::run(erlvlm_binary() + " sweep --grid " + grid.string() + " --out " + out.string(), dir);
  ASSERT_EQ(again.code, 0) << again.out << again.err;
  EXPECT_NE(again.out.find("1 done already, 1 to run"), std::string::npos) << again.out;
  EXPECT_NE(again.out.find("resuming tiny__seed=2"), std::string::npos) << again.out;
  EXPECT_EQ(again.out.find("tiny__seed=1 finished"), std::string::npos) << again.out;
  EXPECT_EQ(fs::last_write_time(first / "metrics.csv"), finished_metrics);  // the finished run untouched
  EXPECT_EQ(last_step(second), "300");
  // The resumed run went on from its checkpoint: what it had rated before the kill it kept.
  const auto resumed_ratings = lines_of(second / "ratings.jsonl");
  ASSERT_GE(resumed_ratings.size(), killed_ratings.size());
  EXPECT_NE(read_file((out / "logs" / "tiny__seed=2.log").string()).find("--resume"), std::string::npos);
  // Nothing left to do: a third sweep starts nothing.
  const auto third = testing::run(erlvlm_binary() + " sweep --grid " + grid.string() + " --out " + out.string(), dir);
  EXPECT_EQ(third.code, 0) << third.err;
  EXPECT_NE(third.out.find("2 done already, 0 to run"), std::string::npos) << third.out;
  // erlvlm report on the sweep directory: its runs, one group (task and method) over both seeds.
  const auto report = testing::run(erlvlm_binary() + " report " + out.string(), dir);
  ASSERT_EQ(report.code, 0) << report.err;
  EXPECT_NE(read_file((out / "report" / "summary.csv").string()).find("\nsweep-into erl-vlm,2,"), std::string::npos)
      << report.out;
  EXPECT_TRUE(fs::exists(out / "report" / "success_rate.png"));
}

// A run that fails makes the sweep's exit status non-zero, with a summary line; the other runs
// still run.
TEST(SweepLocal, AFailedRunIsReportedAndTheOthersRun) {
  const auto [dir, grid, out, preset] = testing::tiny_sweep("local-fail", "{num_train_steps: 100}");
  // A folder that holds someone's file and no run: train refuses it (it never writes into such a folder).
  fs::create_directories(out / "tiny__seed=1");
  write_file_atomic((out / "tiny__seed=1" / "notes.txt").string(), "mine\n");
  write_file_atomic((out / "sweep.yaml").string(), "grid: x\nruns: []\n");
  const auto r = testing::run(erlvlm_binary() + " sweep --grid " + grid.string() + " --out " + out.string() + " --jobs 2", dir);
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.out.find("tiny__seed=1 failed (exit 2)"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("1 finished now, 0 done before, 1 failed"), std::string::npos) << r.out;
  EXPECT_NE(r.err.find("1 of the sweep's runs failed"), std::string::npos) << r.err;
  EXPECT_EQ(last_step(out / "tiny__seed=2"), "100");
  EXPECT_NE(read_file((out / "logs" / "tiny__seed=1.log").string()).find("not empty"), std::string::npos);
  const auto st = testing::run(erlvlm_binary() + " sweep status " + out.string(), dir);
  EXPECT_NE(st.out.find("failed"), std::string::npos) << st.out;
  EXPECT_NE(st.out.find("2 runs: 1 done, 1 failed"), std::string::npos) << st.out;
  // The report takes the runs that have an evaluation and says which it left out.
  const auto report = testing::run(erlvlm_binary() + " report " + out.string() + " --out " + (dir / "report").string(), dir);
  ASSERT_EQ(report.code, 0) << report.err;
  EXPECT_NE(report.err.find("1 of the sweep's runs have no evaluation yet"), std::string::npos) << report.err;
  EXPECT_NE(read_file((dir / "report" / "summary.csv").string()).find("\nsweep-into erl-vlm,1,"), std::string::npos);
}

TEST(SweepLocal, DryRunPrintsTheCommandsAndWritesNothing) {
  const auto dir = scratch("local-dry");
  const std::string preset = testing::write_tiny_preset(dir);
  const auto grid = dir / "grid.yaml";
  write_file_atomic(grid.string(), "preset: " + preset + "\ngrid: {method: [erl-vlm, rbrl]}\n");
  const auto out = dir / "sweep";
  const auto r = testing::run(erlvlm_binary() + " sweep --grid " + grid.string() + " --out " + out.string() +
                                  " --threads 3 --dry-run", dir);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find(" train --quiet --config " + fs::absolute(preset).lexically_normal().string() + " --run-dir " +
                       (out / "tiny__method=rbrl").string() + " method=rbrl threads=3\n"),
            std::string::npos)
      << r.out;
  EXPECT_FALSE(fs::exists(out));
}

}  // namespace
}  // namespace erlvlm::sweep
