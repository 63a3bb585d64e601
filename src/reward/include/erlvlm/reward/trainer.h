#pragma once
// Fits a reward ensemble to ratings (or preferences) with the settings of FitSettings.
#include <torch/torch.h>

#include <functional>
#include <random>
#include <string>
#include <vector>

#include "erlvlm/reward/config.h"
#include "erlvlm/reward/ensemble.h"

namespace erlvlm::reward {

// Segments to learn from: frames [N, H, ...] (uint8 images [N,H,3,S,S] or float [N,H,D]) and
// one rating per segment.
struct RatedSegments {
  torch::Tensor frames;
  std::vector<int64_t> labels;
  int64_t num_classes = 3;
};

struct PassStats {
  double loss = 0;                         // mean over batches and members
  double accuracy = 0;                     // argmax P == label, mean over members
  std::vector<double> class_accuracy;      // per class (NaN when absent)
  std::vector<int64_t> class_counts;
  int64_t steps = 0;
};

struct FitSummary {
  std::vector<PassStats> passes;
  const PassStats& last() const { return passes.back(); }
  bool stopped_early = false;
};

class RewardTrainer {
 public:
  RewardTrainer(RewardEnsemble& ensemble, const FitSettings& settings);

  // One pass over the data (the reference's train_reward()): each member draws its own batch
  // order (stratified or uniform); at each step the members' losses are summed and one Adam
  // step is taken.
  PassStats train_pass(const RatedSegments& data);
  // Up to max_passes passes, stopping once accuracy > acc_stop (after least_passes).
  // `on_pass(i, stats)` is called after each pass (progress display).
  FitSummary fit(const RatedSegments& data,
                 const std::function<void(int64_t, const PassStats&)>& on_pass = {});

  // One gradient step on explicit batches (one index list per member); used by benchmarks.
  double step(const RatedSegments& data, const std::vector<std::vector<int64_t>>& member_batches,
              const std::vector<double>& weights, PassStats* stats = nullptr);

  // RL-VLM-F: one pass over preference pairs; `preferred[i]` is 0 or 1 (unsure: -1, skipped).
  PassStats train_preference_pass(const torch::Tensor& frames_a, const torch::Tensor& frames_b,
                                  const std::vector<int64_t>& preferred);
  // RL-VLM-F's fit: preference passes with fit()'s early stop (epochs, reward_acc_stop,
  // least_reward_update).
  FitSummary fit_preferences(const torch::Tensor& frames_a, const torch::Tensor& frames_b,
                             const std::vector<int64_t>& preferred);

  torch::optim::Adam& optimizer() { return optimizer_; }

 private:
  // Runs `pass` up to max_passes times, stopping once a pass's accuracy passes acc_stop (after
  // least_passes, and not on the last pass, which would end anyway).
  FitSummary fit_passes(const std::function<PassStats()>& pass,
                        const std::function<void(int64_t, const PassStats&)>& on_pass);
  torch::Tensor segment_returns(int64_t member, const torch::Tensor& frames,
                                const std::vector<int64_t>& idx);
  RewardEnsemble& ensemble_;
  FitSettings settings_;
  torch::optim::Adam optimizer_;
  std::mt19937_64 rng_;
};

}  // namespace erlvlm::reward
