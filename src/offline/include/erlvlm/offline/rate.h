#pragma once
// Offline rating: frames of a demonstration dataset rated by a teacher (a VLM through its answer
// store, so no frame is paid for twice, or the synthetic teacher from the per-step ground truth),
// written as a rating dataset that `erlvlm reward fit` reads.
#include <cmath>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "erlvlm/data/demonstrations.h"
#include "erlvlm/reward/dataset.h"
#include "erlvlm/teacher/teacher.h"

namespace erlvlm::offline {

struct RateSettings {
  std::string image_key = "image";  // obs/<key> holding the frames
  int64_t every = 1;                // rate steps 0, every, 2 every, ... of each demo
  int64_t budget = 0;               // > 0: a uniform sample of this many frames instead (seeded)
  uint64_t seed = 0;
  // Progress of a finished task, to rescale the per-step `progress` for the synthetic teacher;
  // NaN: the dataset's task's (env::task_progress_goal).
  double progress_goal = NAN;
  int64_t batch = 32;  // frames per teacher call
  bool show_progress = false;
};

struct RateSummary {
  int64_t frames = 0, rated = 0, failed = 0, from_store = 0;
  std::vector<int64_t> class_counts;
  std::map<std::string, int64_t> failures;  // by failure name
};

// The (demo index, step) pairs to rate, in dataset order.
std::vector<std::pair<size_t, int64_t>> frames_to_rate(const data::Dataset& dataset, const RateSettings& settings);

// Rates the chosen frames and writes out_dir (dataset.yaml, images/<demo>_<step>.png,
// ratings.jsonl with the demo and step of each rating). out_dir must be absent or empty, or
// `replace` given; the dataset is built beside it and renamed into place at the end, so a failed
// run leaves no half-written dataset. A failed query is counted, never written as a rating.
RateSummary rate_dataset(const data::Dataset& dataset, const std::string& origin, teacher::Teacher& teacher,
                         const reward::DatasetInfo& info, const RateSettings& settings, const std::string& out_dir,
                         bool replace);

}  // namespace erlvlm::offline
