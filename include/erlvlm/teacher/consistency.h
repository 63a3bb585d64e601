#pragma once
// The paper's consistency check (appendix F): rate every step of an expert trajectory several
// times, then report per-step agreement between trials and accuracy against task success
// (only the extreme labels count: the lowest is right on a failed step, the highest on a
// successful one), with a picture drawn by gnuplot.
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
  std::vector<double> accuracy;    // per trial (NaN when no extreme label was given)
  double accuracy_mean = 0, accuracy_std = 0;
  int failures = 0;
};

// Each trial rates every step (one single-frame segment per step) in one rate() call. The
// teacher should not answer from its store, or every trial repeats the first.
ConsistencyResult check_consistency(Teacher& teacher, const Trajectory& trajectory, int trials);

// Writes out_dir/consistency.json (the figures and every rating), consistency.dat, the gnuplot
// script consistency.gp and the picture consistency.png (rows: success, then one per trial).
// Throws Error when gnuplot fails (the JSON is written first).
void write_consistency_report(const ConsistencyResult& result, const std::vector<std::string>& labels,
                              const std::string& title, const std::string& out_dir);

}  // namespace erlvlm::teacher
