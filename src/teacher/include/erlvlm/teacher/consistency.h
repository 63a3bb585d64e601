#pragma once
// The paper's consistency check (appendix F): rate every step of an expert trajectory several
// times, then report per-step agreement between trials and accuracy against task success
// (only the extreme labels count: the lowest is right on a failed step, the highest on a
// successful one), with a picture drawn by gnuplot. Steps that repeat the previous step's image
// (a scene at rest after success) weigh together as one step in `accuracy`, so that one image
// held for most of an episode does not decide the figure alone; `step_accuracy` counts every
// step. The two are equal when no image repeats.
#include <optional>
#include <string>
#include <vector>

#include "erlvlm/core/image.h"
#include "erlvlm/teacher/teacher.h"

namespace erlvlm::teacher {

struct Trajectory {
  std::vector<Image> frames;    // one per step
  std::vector<bool> success;    // one per step
  std::vector<double> progress; // optional, one per step (the synthetic teacher uses it)
  std::vector<int> steps;       // the step numbers (for labels)
};

// Reads an env rollout recording (DIR/index.jsonl, one object per step with "episode", "step",
// "frames" (paths relative to DIR; the last one is used), "success", "progress"): the steps of
// `episode`, every `stride`-th one.
Trajectory load_recording(const std::string& dir, int episode, int stride = 1);

struct ConsistencyResult {
  int num_ratings = 0;
  std::vector<bool> success;
  std::vector<int> steps;
  std::vector<std::vector<std::optional<int>>> ratings;  // [trial][step]; empty = failed
  std::vector<double> agreement;   // per step: share of answered trials giving the modal rating
  double mean_agreement = 0;
  std::vector<double> accuracy;    // per trial, runs of one image weighing as one step (NaN when
                                   // no extreme label was given)
  double accuracy_mean = 0, accuracy_std = 0;
  std::vector<double> step_accuracy;  // per trial, every step counting once
  double step_accuracy_mean = 0, step_accuracy_std = 0;
  int failures = 0;
};

// Each trial rates every step (one single-frame segment per step) in one rate() call. The
// teacher should not answer from its store, or every trial repeats the first. The progress the
// teacher is given is the trajectory's, rescaled from its first value (0) to its largest (1), as
// a training run rescales it from the episode's start to progress_goal.
ConsistencyResult check_consistency(Teacher& teacher, const Trajectory& trajectory, int trials);

// Per step, 1 / the length of the run of consecutive identical images it belongs to.
std::vector<double> run_weights(const std::vector<Image>& frames);
// Rescaled to [0, 1] from the first value to the largest (all 0 when none is larger).
std::vector<double> normalized_progress(const std::vector<double>& progress);

// The synthetic teacher's teacher.noise at which check_consistency's accuracy on `trajectory`,
// averaged over teacher seeds 0..seeds-1 of `trials` trials each, equals `target` (bisection;
// the other teacher.* keys as in `config`). 8 when even that much noise stays above the target.
double calibrate_noise(const Trajectory& trajectory, const Config& config, double target, int trials = 10,
                       int seeds = 8);

// Writes out_dir/consistency.json (the figures and every rating), consistency.dat, the gnuplot
// script consistency.gp and the picture consistency.png (rows: success, then one per trial).
// Throws Error when gnuplot fails (the JSON is written first).
void write_consistency_report(const ConsistencyResult& result, const std::vector<std::string>& labels,
                              const std::string& title, const std::string& out_dir);

}  // namespace erlvlm::teacher
