// The local backend: the sweep's runs as child processes of erlvlm, `jobs` at a time.
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <map>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/sweep/sweep.h"
#include "erlvlm/train/run_dir.h"

namespace erlvlm::sweep {
namespace fs = std::filesystem;

namespace {

std::string joined(const std::string& program, const std::vector<std::string>& args) {
  std::string s = program;
  for (const auto& a : args) s += " " + (a.find_first_of(" '\"[]$*?") == std::string::npos ? a : "'" + a + "'");
  return s;
}

// Starts program + args with stdin from /dev/null and stdout and stderr appended to `log`.
pid_t spawn(const std::string& program, const std::vector<std::string>& args, const fs::path& log) {
  const int out = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (out < 0) throw Error("cannot open " + log.string() + ": " + std::strerror(errno));
  std::vector<std::string> argv_text = {program};
  argv_text.insert(argv_text.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : argv_text) argv.push_back(a.data());
  argv.push_back(nullptr);
  const pid_t pid = ::fork();
  if (pid == 0) {
    const int in = ::open("/dev/null", O_RDONLY);
    if (in >= 0) ::dup2(in, 0);
    ::dup2(out, 1);
    ::dup2(out, 2);
    ::execv(program.c_str(), argv.data());
    std::fprintf(stderr, "erlvlm sweep: cannot run %s: %s\n", program.c_str(), std::strerror(errno));
    ::_exit(127);
  }
  ::close(out);
  if (pid < 0) throw Error(std::string("cannot start a run: fork: ") + std::strerror(errno));
  return pid;
}

std::string exit_text(int status) {
  if (WIFSIGNALED(status)) return "signal " + std::to_string(WTERMSIG(status));
  return "exit " + std::to_string(WEXITSTATUS(status));
}

}  // namespace

LocalResult run_local(const fs::path& sweep_dir, const std::vector<Run>& runs, const LocalOptions& o) {
  if (o.jobs < 1) throw Error("--jobs must be >= 1, got " + std::to_string(o.jobs));
  LocalResult result;
  struct Todo {
    const Run* run;
    bool resume;
  };
  std::vector<Todo> todo;
  for (const auto& r : runs) {
    const RunStatus s = run_status(sweep_dir, r);
    if (s.state == State::Done) {
      ++result.skipped;
    } else if (s.state == State::Running) {
      ++result.busy;
      std::printf("%s: running in another process, left alone\n", r.name.c_str());
    } else {
      todo.push_back({&r, fs::exists(run_dir_of(sweep_dir, r) / "config.yaml")});
    }
  }
  std::printf("sweep %s: %zu runs: %d done already, %zu to %s\n", sweep_dir.string().c_str(), runs.size(), result.skipped,
              todo.size(), o.dry_run ? "run (dry run: their commands follow)" : "run");
  if (o.dry_run) {
    for (const auto& t : todo)
      std::printf("%s\n", joined(o.erlvlm, t.resume ? resume_command(sweep_dir, *t.run, o.threads)
                                                    : fresh_command(sweep_dir, *t.run, o.threads)).c_str());
    return result;
  }
  fs::create_directories(sweep_dir / "logs");
  std::map<pid_t, const Run*> live;
  size_t next = 0, ended = 0;
  const auto wait_one = [&] {
    int status = 0;
    pid_t pid;
    while ((pid = ::waitpid(-1, &status, 0)) < 0 && errno == EINTR) {
    }
    auto it = live.find(pid);
    if (pid < 0 || it == live.end()) throw Error(std::string("waiting for a run: ") + std::strerror(errno));
    const Run& r = *it->second;
    live.erase(it);
    ++ended;
    const std::string how = exit_text(status);
    write_file_atomic(exit_file_of(sweep_dir, r).string(), how + "\n");
    const bool ok = how == "exit 0";
    ok ? ++result.succeeded : ++result.failed;
    std::printf("[%zu/%zu] %s %s%s\n", ended, todo.size(), r.name.c_str(), ok ? "finished" : ("failed (" + how + ")").c_str(),
                ok ? "" : (": see " + log_of(sweep_dir, r).string()).c_str());
    std::fflush(stdout);
  };
  while (next < todo.size() || !live.empty()) {
    if (next < todo.size() && static_cast<int>(live.size()) < o.jobs) {
      const Todo& t = todo[next++];
      const auto args = t.resume ? resume_command(sweep_dir, *t.run, o.threads) : fresh_command(sweep_dir, *t.run, o.threads);
      const fs::path log = log_of(sweep_dir, *t.run);
      train::append_text(log, "erlvlm sweep: " + joined(o.erlvlm, args) + "\n");
      std::error_code ec;
      fs::remove(exit_file_of(sweep_dir, *t.run), ec);  // a start clears the last exit
      live[spawn(o.erlvlm, args, log)] = t.run;
      std::printf("%s %s\n", t.resume ? "resuming" : "starting", t.run->name.c_str());
      std::fflush(stdout);
    } else {
      wait_one();
    }
  }
  std::printf("sweep %s: %d finished now, %d done before, %d failed%s\n", sweep_dir.string().c_str(), result.succeeded,
              result.skipped, result.failed, result.busy ? (", " + std::to_string(result.busy) + " running elsewhere").c_str() : "");
  return result;
}

}  // namespace erlvlm::sweep
