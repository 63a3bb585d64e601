#pragma once
// Relabelling: a demonstration dataset with the learned reward of every frame (a reward model
// from `erlvlm reward fit`), written as a new file; the input file is never touched.
#include <cstdint>
#include <string>

namespace erlvlm::offline {

struct RelabelSettings {
  std::string image_key = "image";
  int64_t batch = 256;  // frames per inference call
  int threads = 1;
  bool replace = false;  // an existing output file may be replaced
  bool show_progress = false;
};

struct RelabelSummary {
  int64_t demos = 0, frames = 0;
  double seconds = 0, min_reward = 0, max_reward = 0, mean_reward = 0;
};

// Writes `out_path`: the input's demos with per-step rewards_learned (the ensemble's mean reward of
// the frame step t's action reached, obs row t + 1; the last step takes its own row) and rewards_sparse (offline_train.h's sparse reward); `rewards` stays the
// environment's. Refuses out_path == data_path and, unless replace, an existing out_path.
RelabelSummary relabel_dataset(const std::string& data_path, const std::string& model_dir, const std::string& out_path,
                               const RelabelSettings& settings);

}  // namespace erlvlm::offline
