#pragma once
// `erlvlm sweep`: a grid of training runs (presets x crossed settings), one run directory per
// point, run here N at a time or as a Slurm array. The sweep keeps no state of its own beyond
// sweep.yaml (which runs it has) and logs/: a run's state is read from its run directory, so a
// re-run skips finished runs, resumes killed ones and starts the rest.
//
// A grid file:
//   preset: configs/sweep-into-quick.yaml        # or a list of presets
//   grid: {method: [erl-vlm, rbrl], seed: [1, 2, 3], sac.lr: [3e-4, 1e-3]}   # crossed
//   set: {num_train_steps: 4000}                 # every run
// An axis whose key is not a setting and whose values are maps is a set of variants, each a
// bundle of settings named by its `name:` (ablations that change several keys at once):
//   grid: {variant: [{name: no-mae, reward_loss: ce}, {name: n2, num_ratings: 2, rating_labels: [Bad, Good]}]}
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace erlvlm::sweep {

struct Axis {
  std::string key;                  // as the train command's key=value spells it (sac.lr, teacher.accuracy)
  std::vector<std::string> labels;  // each value as key=value would take it (lists in YAML flow style),
                                    // or a variant's name
  std::vector<std::vector<std::string>> overrides;  // per value: key=value, or a variant's settings
};

struct Grid {
  std::string file;                  // the grid file, for messages
  std::vector<std::string> presets;  // absolute paths
  std::vector<Axis> axes;            // in the file's order
  std::vector<std::string> set;      // key=value, every run
};

// Reads and checks a grid file; a bad one is an Error of one line naming the file and the key.
// Preset paths are relative to the current folder (as erlvlm train --config takes them).
// `extra` (key=value, from the command line) is added to set:, replacing a key set: has.
Grid read_grid(const std::string& path, const std::vector<std::string>& extra = {});

struct Run {
  std::string name;                    // its folder's name in the sweep directory
  std::string preset;                  // absolute path
  std::vector<std::string> overrides;  // the grid file's set, then the point's values
  int64_t num_train_steps = 0;         // resolved (0 until checked)
};

// One run per point of presets x axes, in order (the last axis varies fastest), named
// PRESET-STEM__key=value__key=value (the swept keys only; characters a file name should not
// hold become '_'). Two points with one name are an Error.
std::vector<Run> expand(const Grid& grid);

// Resolves every run's config with the train command's schema and checks (train's
// resolve_train_config), filling num_train_steps; the first bad point is an Error naming the
// grid file, the run and the problem. Nothing is written.
void check_runs(const Grid& grid, std::vector<Run>& runs);

// sweep.yaml in a sweep directory: the grid it came from and its runs.
struct SweepFile {
  std::string grid;
  std::vector<Run> runs;
};
std::filesystem::path sweep_file_path(const std::filesystem::path& sweep_dir);
SweepFile read_sweep_file(const std::filesystem::path& sweep_dir);
// Merges `runs` into the sweep directory's record: a run of the same name must have the same
// preset and overrides except in keys a resume may change (train's resume_may_change), which
// take the new values; runs only in the old record stay. Error (one line) otherwise.
// Returns the merged record without writing it.
SweepFile merge_sweep_file(const std::filesystem::path& sweep_dir, const std::string& grid_file,
                           const std::vector<Run>& runs);
void write_sweep_file(const std::filesystem::path& sweep_dir, const SweepFile& file);

// What a run directory says about its run.
enum class State { NotStarted, Running, Done, Resumable, Failed };
const char* state_name(State s);  // done, running, killed-resumable, not started, failed

struct RunStatus {
  State state = State::NotStarted;
  int64_t step = 0;              // the last step its metrics.csv or checkpoint reached
  int64_t num_train_steps = 0;   // what the sweep asks (or the run's config.yaml says)
  bool has_checkpoint = false;
  std::string last_exit;         // from logs/NAME.exit: "exit 0", "exit 2", "signal 9" ("" when none)
};
// `want_steps` 0: take num_train_steps from the run's config.yaml.
RunStatus run_status(const std::filesystem::path& sweep_dir, const Run& run, int64_t want_steps = 0);

std::filesystem::path run_dir_of(const std::filesystem::path& sweep_dir, const Run& run);
std::filesystem::path log_of(const std::filesystem::path& sweep_dir, const Run& run);
std::filesystem::path exit_file_of(const std::filesystem::path& sweep_dir, const Run& run);

// The erlvlm arguments (after the program) that bring a run forward: a fresh train when its
// folder holds no run yet, else a resume with the overrides a resume may change. `threads` > 0
// adds threads=T.
std::vector<std::string> fresh_command(const std::filesystem::path& sweep_dir, const Run& run, int threads);
std::vector<std::string> resume_command(const std::filesystem::path& sweep_dir, const Run& run, int threads);

// ---- local backend

struct LocalOptions {
  std::string erlvlm;  // the program to run (/proc/self/exe from the command)
  int jobs = 1;
  int threads = 0;     // 0: leave the runs' own threads setting
  bool dry_run = false;
};
struct LocalResult {
  int skipped = 0, busy = 0, succeeded = 0, failed = 0;
};
// Runs every run that is not done, `jobs` at a time, as child processes; each one's output goes
// to logs/NAME.log, its exit status to logs/NAME.exit. Prints a line per start and end and a
// summary. A run another process holds (running) is left alone.
LocalResult run_local(const std::filesystem::path& sweep_dir, const std::vector<Run>& runs, const LocalOptions& o);

// ---- Slurm backend

struct SlurmOptions {
  std::string erlvlm;  // absolute path of the program on the compute nodes
  std::string partition, time;
  int cpus_per_task = 0;  // 0: leave to Slurm; else also the runs' threads unless threads is set
  int threads = 0;
  std::string job_name = "erlvlm-sweep";
};
// The runs a submission takes: those not done, not running and not queued in Slurm already
// (PENDING, RUNNING, REQUEUED... in squeue under this sweep's jobs).
std::vector<Run> runs_to_submit(const std::filesystem::path& sweep_dir, const std::vector<Run>& runs);
// The sbatch array script for the runs that are not done (index i = pending[i]): each task
// resumes its run if the run directory holds one, else starts it; --requeue and a signal trap
// so that a preempted or timed-out task goes back into the queue and resumes.
std::string slurm_script(const std::filesystem::path& sweep_dir, const std::vector<Run>& pending,
                         const SlurmOptions& o);
// Writes the script to sweep_dir/slurm/sweep-N.sbatch and the task-to-run list beside it; returns its path.
std::filesystem::path write_slurm_script(const std::filesystem::path& sweep_dir, const std::vector<Run>& pending,
                                         const SlurmOptions& o);
// Submits it with sbatch --parsable; returns the job id and records it in slurm/jobs.
std::string submit_slurm(const std::filesystem::path& sweep_dir, const std::filesystem::path& script);

// `erlvlm sweep status`: a line per run (state, progress) and, where squeue/sacct exist and the
// sweep was submitted, their state of each array task.
std::string status_text(const std::filesystem::path& sweep_dir);

}  // namespace erlvlm::sweep
