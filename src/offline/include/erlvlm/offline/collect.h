#pragma once
// Demonstrations from the simulator as a human teleoperator gives them, a stand-in for a robot's
// dataset (`erlvlm env collect`): the task's scripted expert with Gaussian action noise, pauses
// where the operator holds still, and a mix of episode kinds:
//   expert   the noisy expert for the whole episode
//   partial  the expert stops helping at a random step before it would have succeeded (found by
//            a noise-free run from the same start), then zero actions or noise only
//   failed   a uniform random policy, or the expert under heavy noise (failed_noise); the
//            operator's random draws are repeated (in dry runs, up to 8 times) until the episode
//            does not succeed, as the noised expert often still does
//   random   every episode with policy "random"
// An episode ends at max_episode_steps or steps_after_success steps after its first success.
//
// Each demo holds per step: actions, rewards (the env's), dones (1 at the last step), states
// (Env::state(), float64, so set_state + render re-renders the frame), obs/state (the observation
// vector), obs/image (Env::render() before the action: the frame the observation shows), and the
// per-step ground truth progress and success of the step's info (after the action, like rewards).
// Demo attributes: kind, success (at any step), first_success (step or -1), reset_seed, and the
// kind's details (stop_step, after_stop; failure). The data attributes record the settings.
#include <cstdint>
#include <functional>
#include <map>
#include <string>

#include <nlohmann/json.hpp>

#include "erlvlm/core/config.h"
#include "erlvlm/data/demonstrations.h"

namespace erlvlm::offline {

// env_args "type" of a file whose env_kwargs are erlvlm env config keys.
inline constexpr const char* kEnvType = "erlvlm-metaworld";

struct CollectSettings {
  int episodes = 50;
  std::string policy = "expert";   // expert: the mix of kinds; random: every episode uniform random
  double noise = 0.3;              // sigma of the Gaussian added to each action component, then clipped
  double partial_fraction = 0.2;   // of the episodes (policy expert); rounded to whole episodes
  double failed_fraction = 0.2;
  double failed_noise = 1.0;       // sigma of a failed episode's heavily noised expert
  double pause_probability = 0.02; // per step: the operator starts holding still (zero motion)
  int pause_max_steps = 10;        // a pause lasts 1..pause_max_steps steps
  int steps_after_success = 10;    // the operator stops this many steps after the first success
  uint64_t seed = 0;               // everything derives from it: episode i's reset seed, noise, kinds

  nlohmann::json to_json() const;  // as recorded in the file's data attributes
};

// Throws Error naming the option ("--noise must be >= 0, got -1") for an unknown policy,
// episodes < 1, noise or failed_noise < 0, a fraction outside [0, 1] or fractions summing over 1,
// a pause probability outside [0, 1], or negative step counts.
void check_settings(const CollectSettings& settings);

// robomimic's env_args for an env config: {"env_name": task, "type": kEnvType, "env_kwargs":
// {every other env key: value}}, and back (keys this build does not know are an Error naming
// `origin`, as is another type).
nlohmann::json env_args_from_config(const Config& env_config);
Config env_config_from_env_args(const nlohmann::json& env_args, const std::string& origin);
// The task of this project a file's env_args name (env_name, "-v2" or not, whatever the type:
// robomimic files of other writers name MetaWorld tasks so too); empty when none.
std::string task_of_env_args(const nlohmann::json& env_args);

// Called after each episode with the number done and the demo just recorded.
using CollectProgress = std::function<void(int done, const data::Demo& demo)>;

// Runs the episodes in an env made from `env_config` (taken as given: the command defaults
// init=random) and returns them as a dataset. Deterministic for a seed and env config.
data::Dataset collect_demonstrations(const Config& env_config, const CollectSettings& settings,
                                     const CollectProgress& progress = {});

// check_settings, a check that the folder of `out` exists and `out` is not a folder, then
// collect_demonstrations and an atomic data::write_hdf5 to `out`. Nothing is written on an error.
data::Dataset collect_to_file(const Config& env_config, const CollectSettings& settings, const std::string& out,
                              const CollectProgress& progress = {});

// What a collected dataset holds, from its demos' kind and success attributes.
struct CollectSummary {
  std::map<std::string, int> demos_by_kind, successes_by_kind;
  int demos = 0, successes = 0;
  int64_t steps = 0;
  double success_rate() const { return demos > 0 ? static_cast<double>(successes) / demos : 0; }
  // "50 demos: 30 expert (29 succeeded), 10 failed (1 succeeded), ...; success rate 0.62, 6120 steps"
  std::string describe() const;
};
CollectSummary summarize(const data::Dataset& dataset);

}  // namespace erlvlm::offline
