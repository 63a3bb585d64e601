#pragma once
// What the sweep tests share: a tiny training preset, scratch folders, running the program.
#include <sys/wait.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "erlvlm/core/system.h"

namespace erlvlm::sweep::testing {

inline std::filesystem::path scratch(const std::string& name) {
  auto p = std::filesystem::path(ERLVLM_BINARY_DIR) / "test_sweep_runs" / name;
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  return p;
}

inline std::string erlvlm_binary() { return std::string(ERLVLM_BINARY_DIR) + "/apps/erlvlm"; }

// tests/train's tiny settings (48 px, 50-step episodes, 300 steps, small nets, 24 queries) as a
// preset, with a checkpoint every 50 steps so that a killed run has one to resume from.
inline std::string write_tiny_preset(const std::filesystem::path& dir, const std::string& stem = "tiny") {
  const auto path = dir / (stem + ".yaml");
  write_file_atomic(path.string(),
                    "task: sweep-into\n"
                    "task_description: place the green cube so that it lies on the square hole\n"
                    "image_size: 48\nmax_episode_steps: 50\nnum_train_steps: 300\nnum_seed_steps: 60\n"
                    "num_unsup_steps: 60\nnum_interact: 60\nreward_batch: 10\nmax_feedback: 24\n"
                    "eval_frequency: 100\nnum_eval_episodes: 1\nsave_interval: 50\nreset_update: 5\n"
                    "sac: {hidden: 32, layers: 2, batch_size: 32}\n"
                    "ensemble_size: 2\nreward_train_batch: 16\nepochs: 2\n"
                    "teacher: {thresholds: [0.2, 0.6]}\nseed: 3\nthreads: 1\nprogress: false\n");
  return path.string();
}

// A scratch folder with the tiny preset, grid.yaml sweeping seed over 1 and 2 (plus `set`, YAML
// flow-map text, when given) and the sweep directory's path (not made).
struct TinySweep {
  std::filesystem::path dir, grid, out;
  std::string preset;
};
inline TinySweep tiny_sweep(const std::string& name, const std::string& set = "") {
  TinySweep t;
  t.dir = scratch(name);
  t.preset = write_tiny_preset(t.dir);
  t.grid = t.dir / "grid.yaml";
  write_file_atomic(t.grid.string(), "preset: " + t.preset + "\ngrid: {seed: [1, 2]}\n" + (set.empty() ? "" : "set: " + set + "\n"));
  t.out = t.dir / "sweep";
  return t;
}

struct Ran {
  int code = -1;  // exit status, -1 when killed
  std::string out, err;
};

// Runs a shell command line, its stdout and stderr captured.
inline Ran run(const std::string& line, const std::filesystem::path& scratch_dir) {
  const auto out = scratch_dir / "cmd.out", err = scratch_dir / "cmd.err";
  const int rc = std::system(("(" + line + ") > " + out.string() + " 2> " + err.string()).c_str());
  Ran r;
  r.code = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  r.out = read_file(out.string());
  r.err = read_file(err.string());
  return r;
}

inline std::vector<std::string> lines_of(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::vector<std::string> out;
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

}  // namespace erlvlm::sweep::testing
