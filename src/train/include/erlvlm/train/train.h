#pragma once
// The online loop of ERL-VLM (Algorithm 1 of the paper) and what surrounds it: the run
// directory, checkpoints and resume, evaluation.
//
// Schedule (PEBBLE / ERL-VLM): num_seed_steps uniformly random actions; num_unsup_steps of
// unsupervised pre-training (SAC on the k-NN state-entropy reward, k = 5); at the first feedback
// step a rating session, a reward fit, relabelling of the replay buffer, a critic reset and
// reset_update gradient steps; afterwards a rating session every num_interact steps with
// reward_batch segments until max_feedback queries are spent, each followed by a fit and a
// relabelling; one SAC update per env step. Policy learning is state-based; the reward model
// sees the frame after each step (image_size pixels), or for method=env-reward the task's
// own reward (method=none: 0) is used and no teacher is asked.
//
// A run directory holds config.yaml (resolved), metrics.csv, ratings.jsonl + images/ (a rating
// dataset in the foundation's format; preferences.jsonl for rl-vlm-f), answers/ (the teacher's
// answer store), checkpoints/latest/, expert_reward.csv, run.json.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "erlvlm/core/config.h"

namespace erlvlm::train {

// env_config_schema() + teacher_config_schema() + reward_config_schema() + the loop's keys.
ConfigSchema train_config_schema();

// `teacher=KIND` on the command line means teacher.kind=KIND (teacher.* keys exist, so
// `teacher` cannot be a key of its own). Other overrides pass through.
std::vector<std::string> map_overrides(const std::vector<std::string>& overrides);

// Resolves a preset + overrides and checks what can be checked before any work: the method,
// the task name, the budget and schedule.
Config resolve_train_config(const std::vector<std::string>& yaml_files,
                            const std::vector<std::string>& overrides);

struct TrainOptions {
  std::string run_dir;
  bool resume = false;
  bool show_progress = true;
  // Testing: stop (as if killed) once this step is reached; 0 = never.
  int64_t stop_after_step = 0;
  // Polled before every step; once it returns true the loop finishes the episode in progress,
  // saves a checkpoint and returns with `stopped` set (a later resume goes on from there).
  std::function<bool()> should_stop;
};

struct TrainResult {
  int64_t steps = 0;
  double final_success = 0;
  int64_t queries_spent = 0;
  int64_t ratings = 0;
  double wall_s = 0;
  bool stopped = false;  // by should_stop, before num_train_steps
};

// Runs (or resumes) the loop. A fresh run refuses a run directory that already holds a run;
// a resume refuses a config that differs in a key that matters (resume_compatible()).
TrainResult run_training(const Config& config, const TrainOptions& options);

// The configuration saved in a run directory (config.yaml).
Config load_run_config(const std::string& run_dir);
// Keys a resume may change (schedule length, evaluation, threads, timeouts, display).
bool resume_may_change(const std::string& key);

struct EvalOptions {
  int episodes = 10;
  std::string record_dir;  // frames of each episode (PNG) when set
  bool show_progress = false;
};
struct EvalResult {
  double success_rate = 0, mean_true_return = 0, mean_learned_return = 0;
  int episodes = 0;
  int64_t checkpoint_step = 0;
  // The reward inference's precision here, and the run's (they differ for a bf16 run on a CPU
  // without AVX512-BF16, which evaluates in fp32).
  std::string reward_precision, run_reward_precision;
};
// Loads the last checkpoint of a run and evaluates the deterministic policy.
EvalResult evaluate_run(const std::string& run_dir, const EvalOptions& options);

// `erlvlm report`: plots (gnuplot, PNG) of one or more runs into out_dir; returns the files.
std::vector<std::string> write_report(const std::vector<std::string>& run_dirs, const std::string& out_dir);

}  // namespace erlvlm::train
