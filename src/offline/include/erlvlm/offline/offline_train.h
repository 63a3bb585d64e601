#pragma once
// Offline training on a demonstration dataset (the paper's section 5.3): IQL on the dataset's
// transitions with the learned, the sparse or the environment reward, or behaviour cloning with
// the same policy network; the policy acts on a state key of the observations. Evaluation runs in
// the simulator when the dataset names a task of this project (env_args), with the run directory,
// metrics.csv, checkpoints and resume of online training (erlvlm report reads the run alike).
#include <cstdint>
#include <string>
#include <vector>

#include "erlvlm/core/config.h"
#include "erlvlm/data/demonstrations.h"
#include "erlvlm/train/train.h"

namespace erlvlm::offline {

enum class Algo { Iql, Bc };
enum class RewardSource { Learned, Sparse, Env };

// The per-step arrays `offline relabel` writes beside `rewards` (the environment's reward).
inline constexpr const char* kLearnedRewardKey = "rewards_learned";
inline constexpr const char* kSparseRewardKey = "rewards_sparse";

// data, algo, reward, state_key, the schedule (num_train_steps, eval_frequency, num_eval_episodes,
// save_interval), seed, threads, iql.* and the env keys of the evaluation environment.
ConfigSchema offline_train_config_schema();

// Resolves a preset + overrides and checks what can be checked before any work (the algorithm,
// the reward source, the schedule, that the data file exists).
Config resolve_offline_config(const std::vector<std::string>& yaml_files, const std::vector<std::string>& overrides);

// The reward of every step, demo after demo. Sparse: 1 at the last step of each demo that ends
// in success (attribute "success" or per-step "success"), 1 at every demo's last step when the
// dataset says nothing of success (the paper's demonstrations all succeed), else 0. Learned: the
// per-step `rewards_learned` (an Error naming the file when a demo lacks it).
std::vector<float> step_rewards(const data::Dataset& dataset, RewardSource source, const std::string& origin);

// Runs (or resumes) an offline run. The config's `data` is read once; a resume refuses a
// dataset of another size or a config that differs in a key that matters.
train::TrainResult run_offline_training(const Config& config, const train::TrainOptions& options);

}  // namespace erlvlm::offline
