// The Slurm backend (an sbatch array script, submitted with sbatch) and `erlvlm sweep status`.
// Slurm schedules; the script only maps an array index to its run and passes signals on.
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/sweep/sweep.h"

namespace erlvlm::sweep {
namespace fs = std::filesystem;

namespace {

std::string quoted(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

std::string bash_array(const std::string& program, const std::vector<std::string>& args) {
  std::string s = "(" + quoted(program);
  for (const auto& a : args) s += " " + quoted(a);
  return s + ")";
}

bool on_path(const std::string& tool) {
  const char* path = std::getenv("PATH");
  std::stringstream dirs(path ? path : "");
  std::string d;
  while (std::getline(dirs, d, ':'))
    if (!d.empty() && ::access((fs::path(d) / tool).c_str(), X_OK) == 0) return true;
  return false;
}

// Runs a shell command line; its stdout and exit status.
std::pair<std::string, int> run_command(const std::string& line) {
  FILE* p = ::popen(line.c_str(), "r");
  if (!p) return {"", -1};
  std::string out;
  char buf[4096];
  for (size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) out.append(buf, n);
  const int status = ::pclose(p);
  return {out, WIFEXITED(status) ? WEXITSTATUS(status) : -1};
}

fs::path slurm_dir(const fs::path& sweep_dir) { return sweep_dir / "slurm"; }

// slurm/jobs: "JOB_ID SCRIPT_STEM" per submission, oldest first; SCRIPT_STEM.tasks maps its
// array indices to runs ("INDEX NAME" a line).
std::vector<std::pair<std::string, std::map<std::string, std::string>>> submitted_jobs(const fs::path& sweep_dir) {
  std::vector<std::pair<std::string, std::map<std::string, std::string>>> jobs;
  std::ifstream in(slurm_dir(sweep_dir) / "jobs");
  std::string id, stem;
  while (in >> id >> stem) {
    std::map<std::string, std::string> tasks;
    std::ifstream t(slurm_dir(sweep_dir) / (stem + ".tasks"));
    std::string index, name;
    while (t >> index >> name) tasks[index] = name;
    jobs.emplace_back(id, std::move(tasks));
  }
  return jobs;
}

// Each run's Slurm task and its state ("12_3 RUNNING"), from squeue, then sacct for tasks no
// longer queued; the newest submission of a run wins. Empty without the tools.
std::map<std::string, std::string> slurm_states(const fs::path& sweep_dir) {
  std::map<std::string, std::string> by_run;
  const auto jobs = submitted_jobs(sweep_dir);
  if (jobs.empty()) return by_run;
  std::string ids;
  for (const auto& j : jobs) ids += (ids.empty() ? "" : ",") + j.first;
  std::map<std::string, std::string> task_state;  // "12_3" -> state
  const auto take = [&](const std::string& text, char sep) {
    std::stringstream lines(text);
    std::string line;
    while (std::getline(lines, line)) {
      const size_t at = line.find(sep);
      if (at == std::string::npos) continue;
      const std::string task = line.substr(0, at), state = line.substr(at + 1);
      if (!task_state.count(task)) task_state[task] = state.substr(0, state.find(' '));
    }
  };
  if (on_path("squeue")) take(run_command("squeue -h -r -j " + ids + " -o '%i %T' 2>/dev/null").first, ' ');
  if (on_path("sacct")) {
    auto [text, rc] = run_command("sacct -n -X -P -j " + ids + " -o JobID,State 2>/dev/null");
    if (rc == 0) take(text, '|');
  }
  for (const auto& [id, tasks] : jobs)
    for (const auto& [index, name] : tasks) {
      const std::string task = id + "_" + index;
      by_run[name] = task + " " + (task_state.count(task) ? task_state[task] : "(not known to squeue/sacct)");
    }
  return by_run;
}

}  // namespace

std::vector<Run> runs_to_submit(const fs::path& sweep_dir, const std::vector<Run>& runs) {
  const auto slurm = slurm_states(sweep_dir);
  std::vector<Run> out;
  for (const auto& r : runs) {
    const State s = run_status(sweep_dir, r).state;
    if (s == State::Done || s == State::Running) continue;
    if (slurm.count(r.name)) {
      const std::string state = slurm.at(r.name).substr(slurm.at(r.name).find(' ') + 1);
      if (state.rfind("PENDING", 0) == 0 || state.rfind("RUNNING", 0) == 0 || state.rfind("REQUEUE", 0) == 0 ||
          state.rfind("CONFIGURING", 0) == 0 || state.rfind("SUSPENDED", 0) == 0 || state.rfind("COMPLETING", 0) == 0)
        continue;
    }
    out.push_back(r);
  }
  return out;
}

std::string slurm_script(const fs::path& sweep_dir, const std::vector<Run>& pending, const SlurmOptions& o) {
  if (pending.empty()) throw Error("slurm: no run to submit");
  const fs::path dir = fs::absolute(sweep_dir).lexically_normal();
  const int threads = o.threads > 0 ? o.threads : o.cpus_per_task;
  std::string s = "#!/bin/bash\n# erlvlm sweep " + dir.string() + ": " + std::to_string(pending.size()) +
                  " runs as a Slurm array, one task a run (written by erlvlm sweep --backend slurm).\n";
  s += "#SBATCH --job-name=" + o.job_name + "\n";
  s += "#SBATCH --array=0-" + std::to_string(pending.size() - 1) + "\n";
  // A preempted task goes back into the queue (PreemptMode=REQUEUE) and resumes its run.
  s += "#SBATCH --requeue\n#SBATCH --open-mode=append\n";
  s += "#SBATCH --output=" + (dir / "logs" / "slurm-%A_%a.out").string() + "\n";
  // USR1 to this script 120 s before the time limit: it requeues the task (see below).
  s += "#SBATCH --signal=B:USR1@120\n";
  if (!o.partition.empty()) s += "#SBATCH --partition=" + o.partition + "\n";
  if (!o.time.empty()) s += "#SBATCH --time=" + o.time + "\n";
  if (o.cpus_per_task > 0) s += "#SBATCH --cpus-per-task=" + std::to_string(o.cpus_per_task) + "\n";
  s += "set -u\ncase \"$SLURM_ARRAY_TASK_ID\" in\n";
  for (size_t i = 0; i < pending.size(); ++i) {
    const Run& r = pending[i];
    s += "  " + std::to_string(i) + ") NAME=" + quoted(r.name) + "\n     FRESH=" +
         bash_array(o.erlvlm, fresh_command(dir, r, threads)) + "\n     RESUME=" +
         bash_array(o.erlvlm, resume_command(dir, r, threads)) + " ;;\n";
  }
  s += "  *) echo \"erlvlm sweep: no run for array task $SLURM_ARRAY_TASK_ID\" >&2; exit 2 ;;\nesac\n";
  s += "DIR=" + quoted(dir.string()) + "/$NAME\nLOG=" + quoted((dir / "logs").string()) + "/$NAME.log\nEXIT=" +
       quoted((dir / "logs").string()) + "/$NAME.exit\n";
  s += R"SH(mkdir -p "$(dirname "$LOG")"
# A run directory with config.yaml holds a run: resume it (from its last checkpoint, or from
# the start when it stopped before its first one); else start it.
if [ -f "$DIR/config.yaml" ]; then CMD=("${RESUME[@]}"); else CMD=("${FRESH[@]}"); fi
TASK="${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}"
echo "erlvlm sweep: slurm task $TASK (restart ${SLURM_RESTART_COUNT:-0}) on $(hostname): ${CMD[*]}" >> "$LOG"
rm -f "$EXIT"
"${CMD[@]}" >> "$LOG" 2>&1 &
child=$!
# Near the time limit (--signal): stop the run, which resumes from its last checkpoint, and put
# this task back into the queue. Preemption and scancel send TERM: pass it on to the run.
requeue() {
  echo "erlvlm sweep: time limit near: requeueing $TASK" >> "$LOG"
  kill -TERM "$child" 2>/dev/null
  scontrol requeue "$TASK"
}
trap requeue USR1
trap 'kill -TERM "$child" 2>/dev/null' TERM
# wait returns early when a trap runs: wait again until the run has ended.
while :; do
  wait "$child"
  rc=$?
  kill -0 "$child" 2>/dev/null || break
done
echo "exit $rc" > "$EXIT"
exit "$rc"
)SH";
  return s;
}

fs::path write_slurm_script(const fs::path& sweep_dir, const std::vector<Run>& pending, const SlurmOptions& o) {
  fs::create_directories(slurm_dir(sweep_dir));
  fs::create_directories(sweep_dir / "logs");
  int n = 1;
  while (fs::exists(slurm_dir(sweep_dir) / ("sweep-" + std::to_string(n) + ".sbatch"))) ++n;
  const std::string stem = "sweep-" + std::to_string(n);
  std::string tasks;
  for (size_t i = 0; i < pending.size(); ++i) tasks += std::to_string(i) + " " + pending[i].name + "\n";
  write_file_atomic((slurm_dir(sweep_dir) / (stem + ".tasks")).string(), tasks);
  const fs::path script = slurm_dir(sweep_dir) / (stem + ".sbatch");
  write_file_atomic(script.string(), slurm_script(sweep_dir, pending, o));
  return script;
}

std::string submit_slurm(const fs::path& sweep_dir, const fs::path& script) {
  if (!on_path("sbatch")) throw Error("sbatch is not on PATH: the Slurm backend submits with Slurm's own sbatch (" +
                                      script.string() + " is written; submit it where Slurm is)");
  auto [out, rc] = run_command("sbatch --parsable " + quoted(script.string()) + " 2>&1");
  while (!out.empty() && (out.back() == '\n' || out.back() == '\r')) out.pop_back();
  if (rc != 0) throw Error("sbatch " + script.string() + " failed: " + out.substr(0, out.find('\n')));
  const std::string id = out.substr(out.rfind('\n') == std::string::npos ? 0 : out.rfind('\n') + 1);
  const std::string job = id.substr(0, id.find(';'));  // --parsable: "ID" or "ID;CLUSTER"
  if (job.empty() || job.find_first_not_of("0123456789") != std::string::npos)
    throw Error("sbatch " + script.string() + " answered " + out + " (expected a job id)");
  std::ofstream jobs(slurm_dir(sweep_dir) / "jobs", std::ios::app);
  jobs << job << " " << script.stem().string() << "\n";
  if (!jobs.flush()) throw Error("cannot write " + (slurm_dir(sweep_dir) / "jobs").string());
  return job;
}

std::string status_text(const fs::path& sweep_dir) {
  const SweepFile f = read_sweep_file(sweep_dir);
  const auto slurm = slurm_states(sweep_dir);
  std::map<State, int> counts;
  size_t width = 0;
  for (const auto& r : f.runs) width = std::max(width, r.name.size());
  std::string out;
  for (const auto& r : f.runs) {
    const RunStatus s = run_status(sweep_dir, r);
    ++counts[s.state];
    char line[512];
    std::snprintf(line, sizeof line, "%-*s  %-16s  step %lld/%lld", static_cast<int>(width), r.name.c_str(),
                  state_name(s.state), static_cast<long long>(s.step), static_cast<long long>(s.num_train_steps));
    out += line;
    if (!s.last_exit.empty() && s.state != State::Done && s.state != State::Running) out += "  last " + s.last_exit;
    if (slurm.count(r.name)) out += "  slurm " + slurm.at(r.name);
    out += "\n";
  }
  out += std::to_string(f.runs.size()) + " runs:";
  bool first = true;
  for (State st : {State::Done, State::Running, State::Resumable, State::NotStarted, State::Failed})
    if (counts[st]) out += std::string(first ? " " : ", ") + std::to_string(counts[st]) + " " + state_name(st), first = false;
  return out + "\n";
}

}  // namespace erlvlm::sweep
