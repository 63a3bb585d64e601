#pragma once
// Evaluation of a run's policy (deterministic, on the run's evaluation episodes) and the learned
// reward along the task's scripted expert (figure 15 of the paper). Online and offline runs use them.
#include <filesystem>
#include <functional>
#include <string>

#include "erlvlm/core/image.h"
#include "erlvlm/env/env.h"
#include "erlvlm/train/train.h"

namespace erlvlm::train {

// The learned reward of one rendered frame; empty when the run has none.
using FrameReward = std::function<float(const Image&)>;
// The deterministic action for an observation (SAC's or IQL's mean action).
using Policy = std::function<void(const float* observation, float* action)>;

// `episodes` episodes from eval_episode_seed(seed, e). With `learned`, every step is rendered
// and the learned return summed (else mean_learned_return is NaN); with `record_dir`, each
// episode's frames are written there as episode_EEE/frame_TTTT.png.
EvalResult evaluate_policy(env::Env& env, const Policy& policy, uint64_t seed, int episodes, const FrameReward& learned,
                           const std::string& record_dir, bool show_progress);

// One expert episode from the first evaluation start: t, progress, success, true and learned
// reward per step, as CSV.
void write_expert_curve(env::Env& env, uint64_t seed, double progress_goal, const FrameReward& learned,
                        const std::filesystem::path& file);

}  // namespace erlvlm::train
