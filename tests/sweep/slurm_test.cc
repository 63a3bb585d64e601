// The Slurm backend: the array script's content and behaviour (run by bash with a stand-in
// program), and the whole backend against a real single-node Slurm (Debian's slurm-wlm and
// munge) that the test starts in a folder of its own.
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <thread>

#include "erlvlm/sweep/sweep.h"
#include "sweep_testing.h"

namespace erlvlm::sweep {
namespace {
namespace fs = std::filesystem;
using testing::erlvlm_binary;
using testing::lines_of;
using testing::run;

std::vector<Run> two_runs(const fs::path& grid) {
  Grid g = read_grid(grid.string());
  auto runs = expand(g);
  check_runs(g, runs);
  return runs;
}

TEST(SlurmScript, OneArrayTaskPerRunWithRequeueAndTheSignalTrap) {
  const auto [dir, grid, out, preset] = testing::tiny_sweep("slurm-script");
  const auto runs = two_runs(grid);
  SlurmOptions o;
  o.erlvlm = "/opt/erlvlm/bin/erlvlm";
  o.partition = "cpu";
  o.time = "02:00:00";
  o.cpus_per_task = 4;
  const std::string s = slurm_script(out, runs, o);
  for (const std::string line : {"#SBATCH --array=0-1\n", "#SBATCH --requeue\n", "#SBATCH --partition=cpu\n",
                                 "#SBATCH --time=02:00:00\n", "#SBATCH --cpus-per-task=4\n", "#SBATCH --signal=B:USR1@",
                                 "trap requeue USR1\n", "scontrol requeue \"$TASK\"", "#SBATCH --open-mode=append\n"})
    EXPECT_NE(s.find(line), std::string::npos) << line << "\n" << s;
  EXPECT_NE(s.find("'--resume' '" + (out / "tiny__seed=2").string() + "'"), std::string::npos) << s;
  EXPECT_NE(s.find("'threads=4'"), std::string::npos) << s;  // the task's CPUs
  SlurmOptions bare;
  bare.erlvlm = o.erlvlm;
  const std::string b = slurm_script(out, runs, bare);
  EXPECT_EQ(b.find("--partition"), std::string::npos);
  EXPECT_EQ(b.find("threads="), std::string::npos);
}

// The script run by bash as Slurm would run array task 1, with a program that records its
// arguments: a fresh train while the run directory holds no run, a resume once it does.
TEST(SlurmScript, ATaskStartsItsRunOrResumesIt) {
  const auto [dir, grid, out, preset] = testing::tiny_sweep("slurm-script-run");
  const auto runs = two_runs(grid);
  const auto fake = dir / "fake-erlvlm";
  write_file_atomic(fake.string(), "#!/bin/sh\necho \"$@\" >> " + (dir / "calls").string() + "\nexit 0\n");
  fs::permissions(fake, fs::perms::owner_all);
  SlurmOptions o;
  o.erlvlm = fake.string();
  const fs::path script = write_slurm_script(out, runs, o);
  const std::string env = "SLURM_ARRAY_JOB_ID=7 SLURM_ARRAY_TASK_ID=1 bash " + script.string();
  ASSERT_EQ(run(env, dir).code, 0);
  fs::create_directories(out / "tiny__seed=2");
  write_file_atomic((out / "tiny__seed=2" / "config.yaml").string(), "seed: 2\n");
  ASSERT_EQ(run(env, dir).code, 0);
  const auto calls = lines_of(dir / "calls");
  ASSERT_EQ(calls.size(), 2u);
  EXPECT_EQ(calls[0].rfind("train --quiet --config ", 0), 0u) << calls[0];
  EXPECT_NE(calls[0].find("--run-dir " + (out / "tiny__seed=2").string() + " seed=2"), std::string::npos) << calls[0];
  EXPECT_EQ(calls[1], "train --quiet --resume " + (out / "tiny__seed=2").string());
  EXPECT_EQ(read_file((out / "logs" / "tiny__seed=2.exit").string()), "exit 0\n");
  EXPECT_NE(read_file((out / "logs" / "tiny__seed=2.log").string()).find("slurm task 7_1"), std::string::npos);
  EXPECT_EQ(lines_of(out / "slurm" / "sweep-1.tasks"), (std::vector<std::string>{"0 tiny__seed=1", "1 tiny__seed=2"}));
}

// ---- a real single-node Slurm

int free_port() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t n = sizeof a;
  bind(fd, reinterpret_cast<sockaddr*>(&a), n);
  getsockname(fd, reinterpret_cast<sockaddr*>(&a), &n);
  const int port = ntohs(a.sin_port);
  close(fd);
  return port;
}

// munged with its own key and socket, slurmctld and slurmd as root with their own ports,
// spool and state folders; no cgroups (proctrack/linuxproc, task/none), no accounting.
class LocalSlurm : public ::testing::Test {
 protected:
  void SetUp() override {
    for (const char* tool : {"/usr/sbin/munged", "/usr/sbin/slurmctld", "/usr/sbin/slurmd", "/usr/bin/sbatch"})
      if (!fs::exists(tool))
        GTEST_SKIP() << "no local Slurm: " << tool << " is missing (scripts/setup.sh --with-slurm installs them)";
    if (geteuid() != 0) GTEST_SKIP() << "no local Slurm: slurmd must run as root to start jobs (this test runs as uid " << geteuid() << ")";
    // A folder of its own per test (munged's socket path must stay under 108 bytes).
    char tmpl[] = "/tmp/erlvlm-slurm-XXXXXX";
    if (!mkdtemp(tmpl)) GTEST_SKIP() << "no local Slurm: cannot make a folder in /tmp";
    dir_ = tmpl;
    fs::create_directories(dir_ / "munge");
    fs::create_directories(dir_ / "state");
    fs::create_directories(dir_ / "spool");
    fs::permissions(dir_ / "munge", fs::perms::owner_all);
    const std::string m = (dir_ / "munge").string();
    if (run("dd if=/dev/urandom of=" + m + "/munge.key bs=1024 count=1 && chmod 400 " + m + "/munge.key", dir_).code != 0)
      GTEST_SKIP() << "no local Slurm: cannot write a munge key";
    const auto munged = run("/usr/sbin/munged --force --key-file=" + m + "/munge.key --socket=" + m + "/munge.socket --pid-file=" +
                                m + "/munged.pid --log-file=" + m + "/munged.log --seed-file=" + m + "/munged.seed",
                            dir_);
    if (munged.code != 0) GTEST_SKIP() << "no local Slurm: munged did not start: " << munged.err;
    char host[256] = {};
    gethostname(host, sizeof host - 1);
    const std::string h = std::string(host).substr(0, std::string(host).find('.'));
    const std::string d = dir_.string();
    write_file_atomic((dir_ / "slurm.conf").string(),
                      "ClusterName=erlvlmtest\nSlurmctldHost=" + h + "(127.0.0.1)\nSlurmUser=root\nSlurmdUser=root\n"
                      "SlurmctldPort=" + std::to_string(free_port()) + "\nSlurmdPort=" + std::to_string(free_port()) +
                      "\nAuthType=auth/munge\nCredType=cred/munge\nAuthInfo=socket=" + m + "/munge.socket\n"
                      "StateSaveLocation=" + d + "/state\nSlurmdSpoolDir=" + d + "/spool\nSlurmctldPidFile=" + d +
                      "/slurmctld.pid\nSlurmdPidFile=" + d + "/slurmd.pid\nSlurmctldLogFile=" + d +
                      "/slurmctld.log\nSlurmdLogFile=" + d + "/slurmd.log\n"
                      "ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\nSelectType=select/cons_tres\n"
                      "SelectTypeParameters=CR_CPU\nMpiDefault=none\nReturnToService=2\nSchedulerType=sched/backfill\n"
                      "JobCompType=jobcomp/none\nAccountingStorageType=accounting_storage/none\n"
                      "JobAcctGatherType=jobacct_gather/none\nSlurmdParameters=config_overrides\n"
                      "NodeName=" + h + " NodeAddr=127.0.0.1 CPUs=2 State=UNKNOWN\n"
                      "PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n");
    setenv("SLURM_CONF", (dir_ / "slurm.conf").c_str(), 1);
    const auto ctld = run("/usr/sbin/slurmctld -c", dir_);
    if (ctld.code != 0) GTEST_SKIP() << "no local Slurm: slurmctld did not start: " << ctld.err << read_file(d + "/slurmctld.log");
    started_ = true;
    const auto slurmd = run("/usr/sbin/slurmd", dir_);
    if (slurmd.code != 0) GTEST_SKIP() << "no local Slurm: slurmd did not start: " << slurmd.err << read_file(d + "/slurmd.log");
    for (auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
         std::chrono::steady_clock::now() < deadline;) {
      if (run("sinfo -h -o %t", dir_).out.rfind("idle", 0) == 0) return;
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    GTEST_SKIP() << "no local Slurm: its node never became idle: " << run("sinfo", dir_).out;
  }
  void TearDown() override {
    if (started_) run("scontrol shutdown", dir_);
    const auto pid_file = dir_ / "munge" / "munged.pid";
    if (!dir_.empty() && fs::exists(pid_file)) {
      const pid_t pid = std::atoi(read_file(pid_file.string()).c_str());
      if (pid > 0) kill(pid, SIGTERM);
    }
    unsetenv("SLURM_CONF");
    std::error_code ignored;
    if (!dir_.empty()) fs::remove_all(dir_, ignored);
  }
  // Polls `done` every 100 ms (a hang guard, not a timing) and says whether it came true.
  template <typename F>
  bool wait_for(F done, int seconds = 300) {
    for (auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
         std::chrono::steady_clock::now() < deadline; std::this_thread::sleep_for(std::chrono::milliseconds(100)))
      if (done()) return true;
    return false;
  }
  fs::path dir_;
  bool started_ = false;
};

std::string status_of(const fs::path& out, const std::string& run_name) {
  const auto s = run(erlvlm_binary() + " sweep status " + out.string(), out.parent_path()).out;
  const size_t at = s.find(run_name + " ");
  return at == std::string::npos ? "" : s.substr(at, s.find('\n', at) - at);
}

// Two runs as an array; one task cancelled (scancel) once its run has a checkpoint; the sweep
// submitted again takes only that run, which resumes and finishes.
// Long enough (tens of seconds) that the cancel lands while the run is under way.
TEST_F(LocalSlurm, ACancelledTaskResumesWhenTheSweepIsSubmittedAgain) {
  const auto sweep = testing::tiny_sweep("slurm-sweep", "{num_train_steps: 4000}");
  const fs::path &work = sweep.dir, &grid = sweep.grid, &out = sweep.out;
  const std::string submit = erlvlm_binary() + " sweep --backend slurm --grid " + grid.string() + " --out " + out.string() +
                             " --cpus-per-task 1";
  const auto first = run(submit, work);
  ASSERT_EQ(first.code, 0) << first.out << first.err;
  ASSERT_NE(first.out.find("2 to submit"), std::string::npos) << first.out;
  const std::string job = lines_of(out / "slurm" / "jobs").at(0).substr(0, lines_of(out / "slurm" / "jobs").at(0).find(' '));
  const auto victim = out / "tiny__seed=2";
  ASSERT_TRUE(wait_for([&] { return fs::exists(victim / "checkpoints/latest/state.json"); }))
      << read_file((dir_ / "slurmd.log").string());
  EXPECT_NE(status_of(out, "tiny__seed=2").find("slurm " + job + "_1 RUNNING"), std::string::npos) << status_of(out, "tiny__seed=2");
  ASSERT_EQ(run("scancel " + job + "_1", work).code, 0);
  ASSERT_TRUE(wait_for([&] { return run("squeue -h -j " + job + " -o %i", work).out.empty(); }));
  const std::string killed = status_of(out, "tiny__seed=2");
  ASSERT_NE(killed.find("killed-resumable"), std::string::npos) << killed << "\n" << read_file((out / "logs/tiny__seed=2.log").string());
  EXPECT_NE(status_of(out, "tiny__seed=1").find("done"), std::string::npos) << status_of(out, "tiny__seed=1");

  const auto again = run(submit, work);
  ASSERT_EQ(again.code, 0) << again.out << again.err;
  EXPECT_NE(again.out.find("1 to submit"), std::string::npos) << again.out;
  EXPECT_EQ(lines_of(out / "slurm" / "sweep-2.tasks"), std::vector<std::string>{"0 tiny__seed=2"});
  ASSERT_TRUE(wait_for([&] { return status_of(out, "tiny__seed=2").find(" done ") != std::string::npos; }))
      << status_of(out, "tiny__seed=2") << "\n" << read_file((out / "logs/tiny__seed=2.log").string());
  EXPECT_NE(status_of(out, "tiny__seed=2").find("step 4000/4000"), std::string::npos);
  const std::string log = read_file((out / "logs/tiny__seed=2.log").string());
  EXPECT_NE(log.find("train --quiet --resume " + victim.string()), std::string::npos) << log;
  // Nothing left: a third submission submits nothing.
  EXPECT_NE(run(submit, work).out.find("0 to submit"), std::string::npos);
}

// What Slurm does near a task's time limit (--signal=B:USR1@120), done by hand: the batch
// script gets USR1, stops its run and requeues itself; the task starts again and resumes.
TEST_F(LocalSlurm, ATaskWarnedOfItsTimeLimitRequeuesItselfAndResumes) {
  const auto sweep = testing::tiny_sweep("slurm-requeue", "{num_train_steps: 4000}");
  const fs::path &work = sweep.dir, &out = sweep.out;
  const auto first = run(erlvlm_binary() + " sweep --backend slurm --grid " + sweep.grid.string() + " --out " + out.string(), work);
  ASSERT_EQ(first.code, 0) << first.out << first.err;
  const std::string job = lines_of(out / "slurm" / "jobs").at(0).substr(0, lines_of(out / "slurm" / "jobs").at(0).find(' '));
  const auto warned = out / "tiny__seed=1";
  ASSERT_TRUE(wait_for([&] { return fs::exists(warned / "checkpoints/latest/state.json"); }));
  ASSERT_EQ(run("scancel --batch --signal=USR1 " + job + "_0", work).code, 0);
  // Slurm holds a requeued task back for a while (its BeginTime); the test lets it start now.
  ASSERT_TRUE(wait_for([&] { return run("squeue -h -j " + job + "_0 -o %T", work).out.rfind("PENDING", 0) == 0; }));
  run("scontrol update JobId=" + job + "_0 StartTime=now", work);
  ASSERT_TRUE(wait_for([&] { return status_of(out, "tiny__seed=1").find(" done ") != std::string::npos; }))
      << status_of(out, "tiny__seed=1") << "\n" << read_file((out / "logs/tiny__seed=1.log").string());
  const std::string log = read_file((out / "logs/tiny__seed=1.log").string());
  EXPECT_NE(log.find("time limit near: requeueing " + job + "_0"), std::string::npos) << log;
  EXPECT_NE(log.find("slurm task " + job + "_0 (restart 1)"), std::string::npos) << log;
  EXPECT_NE(log.find("train --quiet --resume " + warned.string()), std::string::npos) << log;
  EXPECT_EQ(lines_of(out / "slurm" / "jobs").size(), 1u);  // no second submission
}

}  // namespace
}  // namespace erlvlm::sweep
