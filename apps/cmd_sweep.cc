// erlvlm sweep | sweep status
#include <unistd.h>

#include <climits>
#include <cstdio>
#include <filesystem>
#include <memory>

#include "commands.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/sweep/sweep.h"

namespace erlvlm::cli {
namespace fs = std::filesystem;

namespace {

struct SweepArgs {
  std::string grid, out, backend = "local", partition, time, status_dir;
  std::vector<std::string> overrides;
  int jobs = 1, threads = 0, cpus_per_task = 0;
  bool dry_run = false;
};

// The runs are this very program: the binary the sweep runs from, not whatever is on PATH.
std::string this_program() {
  char buf[PATH_MAX];
  const ssize_t n = ::readlink("/proc/self/exe", buf, sizeof buf - 1);
  if (n <= 0) throw Error("cannot find this program's path (/proc/self/exe)");
  return std::string(buf, static_cast<size_t>(n));
}

void run_sweep(const SweepArgs& a) {
  if (a.grid.empty() || a.out.empty()) throw Error("sweep needs --grid GRID.yaml and --out SWEEP_DIR (or: sweep status SWEEP_DIR)");
  if (a.threads < 0) throw Error("--threads must be >= 0, got " + std::to_string(a.threads));
  if (a.cpus_per_task < 0) throw Error("--cpus-per-task must be >= 0, got " + std::to_string(a.cpus_per_task));
  const bool slurm = a.backend == "slurm";
  if (!slurm && (!a.partition.empty() || !a.time.empty() || a.cpus_per_task > 0))
    throw Error("--partition, --time and --cpus-per-task are for --backend slurm");
  // Everything is checked before anything is written: the grid, every point's config, the record.
  const sweep::Grid grid = sweep::read_grid(a.grid, a.overrides);
  std::vector<sweep::Run> runs = sweep::expand(grid);
  sweep::check_runs(grid, runs);
  const fs::path out(a.out);
  if (fs::exists(out) && !fs::is_directory(out)) throw Error(a.out + " exists and is not a folder");
  if (fs::exists(out) && !fs::is_empty(out) && !fs::exists(sweep::sweep_file_path(out)))
    throw Error(a.out + " holds other things and no sweep.yaml: a sweep takes a new or empty folder, or its own");
  const sweep::SweepFile record = sweep::merge_sweep_file(out, grid.file, runs);
  if (!a.dry_run) sweep::write_sweep_file(out, record);
  // The grid's runs as recorded (a resume-changeable key may have taken a new value).
  std::vector<sweep::Run> mine;
  for (const auto& r : runs)
    for (const auto& rec : record.runs)
      if (rec.name == r.name) mine.push_back(rec);

  if (!slurm) {
    sweep::LocalOptions o;
    o.erlvlm = this_program();
    o.jobs = a.jobs;
    o.threads = a.threads;
    o.dry_run = a.dry_run;
    const auto r = sweep::run_local(out, mine, o);
    if (r.failed > 0)
      throw Error(std::to_string(r.failed) + " of the sweep's runs failed (their logs: " + (out / "logs").string() +
                  "); run the sweep again to retry them");
    return;
  }
  sweep::SlurmOptions o;
  o.erlvlm = this_program();
  o.partition = a.partition;
  o.time = a.time;
  o.cpus_per_task = a.cpus_per_task;
  o.threads = a.threads;
  const auto pending = sweep::runs_to_submit(out, mine);
  // A dry run's stdout is the script alone.
  std::fprintf(a.dry_run ? stderr : stdout, "sweep %s: %zu runs, %zu to submit\n", a.out.c_str(), mine.size(), pending.size());
  if (pending.empty()) return;
  if (a.dry_run) {
    std::printf("%s", sweep::slurm_script(out, pending, o).c_str());
    return;
  }
  const fs::path script = sweep::write_slurm_script(out, pending, o);
  const std::string job = sweep::submit_slurm(out, script);
  std::printf("submitted %s as job %s (%zu array tasks); erlvlm sweep status %s\n", script.string().c_str(), job.c_str(),
              pending.size(), a.out.c_str());
}

}  // namespace

void register_sweep_commands(CLI::App& app) {
  auto a = std::make_shared<SweepArgs>();
  auto* sw = app.add_subcommand("sweep", "run a grid of training runs (presets x settings), here or on Slurm; "
                                         "re-running it skips finished runs and resumes killed ones");
  sw->add_option("--grid", a->grid, "grid file: preset: (file or list), grid: (key: [values], crossed), set: (key: value)");
  sw->add_option("--out", a->out, "sweep directory: one run directory per point, sweep.yaml, logs/");
  sw->add_option("--backend", a->backend, "local (child processes here) or slurm (an sbatch array)")
      ->check(CLI::IsMember({"local", "slurm"}));
  sw->add_option("--jobs", a->jobs, "local: runs at a time");
  sw->add_option("--threads", a->threads, "threads=T for every run (0: the runs' own setting; slurm: --cpus-per-task)");
  sw->add_flag("--dry-run", a->dry_run, "print the commands (local) or the sbatch script (slurm); write nothing");
  sw->add_option("--partition", a->partition, "slurm: partition");
  sw->add_option("--time", a->time, "slurm: time limit of each task (a requeued task resumes its run)");
  sw->add_option("--cpus-per-task", a->cpus_per_task, "slurm: CPUs of each task");
  sw->add_option("overrides", a->overrides, "key=value settings for every run, after the grid file's set: "
                                            "(e.g. num_train_steps=4000 for a short try)");
  sw->require_subcommand(0, 1);
  auto* st = sw->add_subcommand("status", "each run's state and progress (and its Slurm task's state)");
  st->add_option("sweep_dir", a->status_dir, "sweep directory")->required();
  st->callback([a] { std::printf("%s", sweep::status_text(a->status_dir).c_str()); });
  sw->callback([a, st] {
    if (st->parsed()) return;
    run_sweep(*a);
  });
}

}  // namespace erlvlm::cli
