// A run's state, read from its run directory and the sweep's logs/, and the commands that bring
// it forward.
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/sweep/sweep.h"
#include "erlvlm/train/run_dir.h"
#include "erlvlm/train/train.h"

namespace erlvlm::sweep {
namespace fs = std::filesystem;

namespace {

// The first cell of metrics.csv's last row (the step of its last evaluation); 0 when none.
int64_t last_metrics_step(const fs::path& metrics) {
  std::ifstream in(metrics);
  std::string line, last;
  std::getline(in, line);  // header
  while (std::getline(in, line))
    if (!line.empty()) last = line;
  try {
    return last.empty() ? 0 : std::stoll(last.substr(0, last.find(',')));
  } catch (const std::exception&) {
    return 0;
  }
}

int64_t checkpoint_step(const train::RunDir& run) {
  if (!run.has_checkpoint()) return 0;
  try {
    const auto state = read_json_file((run.latest_checkpoint() / "state.json").string(), size_t(1) << 30);
    return state.value("step", int64_t{0});
  } catch (const Error&) {
    return 0;
  }
}

// Whether a process holds the run's lock (train holds it for its whole life).
bool locked_by_a_process(const fs::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return false;
  const bool busy = ::flock(fd, LOCK_SH | LOCK_NB) != 0 && errno == EWOULDBLOCK;
  ::close(fd);
  return busy;
}

// Overrides a resume passes on: the keys it may change (a longer schedule, a bigger budget).
std::vector<std::string> resume_overrides(const Run& run) {
  std::vector<std::string> out;
  for (const auto& o : run.overrides)
    if (train::resume_may_change(o.substr(0, o.find('=')))) out.push_back(o);
  return out;
}

}  // namespace

const char* state_name(State s) {
  switch (s) {
    case State::NotStarted: return "not started";
    case State::Running: return "running";
    case State::Done: return "done";
    case State::Resumable: return "killed-resumable";
    case State::Failed: return "failed";
  }
  return "?";
}

fs::path run_dir_of(const fs::path& sweep_dir, const Run& run) { return sweep_dir / run.name; }
// Beside the run directory, not in it: a new run takes only an absent or empty folder.
fs::path log_of(const fs::path& sweep_dir, const Run& run) { return sweep_dir / "logs" / (run.name + ".log"); }
fs::path exit_file_of(const fs::path& sweep_dir, const Run& run) { return sweep_dir / "logs" / (run.name + ".exit"); }

RunStatus run_status(const fs::path& sweep_dir, const Run& run, int64_t want_steps) {
  RunStatus s;
  const train::RunDir dir = train::RunDir::unlocked(run_dir_of(sweep_dir, run));
  if (fs::exists(exit_file_of(sweep_dir, run))) {
    s.last_exit = read_file(exit_file_of(sweep_dir, run).string());
    while (!s.last_exit.empty() && std::isspace(static_cast<unsigned char>(s.last_exit.back()))) s.last_exit.pop_back();
  }
  s.num_train_steps = want_steps > 0 ? want_steps : run.num_train_steps;
  if (!fs::exists(dir.config())) {
    // A fresh run that stopped before writing its config: failed if it said so, else not started.
    s.state = locked_by_a_process(dir.root()) ? State::Running
              : s.last_exit.rfind("exit ", 0) == 0 && s.last_exit != "exit 0" ? State::Failed
                                                                             : State::NotStarted;
    return s;
  }
  if (s.num_train_steps <= 0) {
    try {
      s.num_train_steps = train::load_run_config(dir.root().string()).get_int("num_train_steps");
    } catch (const Error&) {
    }
  }
  s.has_checkpoint = dir.has_checkpoint();
  s.step = std::max(last_metrics_step(dir.metrics()), checkpoint_step(dir));
  // expert_reward.csv is the loop's last write, after its last metrics row.
  if (s.num_train_steps > 0 && s.step >= s.num_train_steps && fs::exists(dir.expert_reward())) {
    s.state = State::Done;
  } else if (locked_by_a_process(dir.root())) {
    s.state = State::Running;
  } else {
    // An error exit (erlvlm exits 2 or 3) failed; a signal (Slurm's "exit 128+N") or no record is a kill.
    int code = -1;
    if (std::sscanf(s.last_exit.c_str(), "exit %d", &code) == 1 && code > 0 && code < 128)
      s.state = State::Failed;
    else
      s.state = State::Resumable;
  }
  return s;
}

std::vector<std::string> fresh_command(const fs::path& sweep_dir, const Run& run, int threads) {
  std::vector<std::string> a = {"train", "--quiet", "--config", run.preset, "--run-dir", run_dir_of(sweep_dir, run).string()};
  a.insert(a.end(), run.overrides.begin(), run.overrides.end());
  if (threads > 0) a.push_back("threads=" + std::to_string(threads));
  return a;
}

std::vector<std::string> resume_command(const fs::path& sweep_dir, const Run& run, int threads) {
  std::vector<std::string> a = {"train", "--quiet", "--resume", run_dir_of(sweep_dir, run).string()};
  for (auto& o : resume_overrides(run)) a.push_back(std::move(o));
  if (threads > 0) a.push_back("threads=" + std::to_string(threads));
  return a;
}

}  // namespace erlvlm::sweep
