#pragma once
// Running whole episodes with the scripted expert or a uniform random policy, and recording
// them for the rating datasets:
//   DIR/episode_000/frame_0000.png ...  the reset frame, then the frame after each step
//   DIR/index.jsonl     one object per step: episode, step, frames (relative to DIR), action,
//                       reward, progress, success
//   DIR/episodes.jsonl  one object per episode: episode, return, success, length
#include <cstdint>
#include <string>
#include <vector>

#include "erlvlm/env/env.h"

namespace erlvlm::env {

enum class Policy { Expert, Random };
Policy parse_policy(const std::string& name);  // "expert" | "random"; throws Error otherwise

struct RolloutOptions {
  Policy policy = Policy::Expert;
  int episodes = 10;
  uint64_t seed = 0;       // episode i resets with seed + i; the random policy uses it too
  std::string record_dir;  // empty: do not record
  bool show_progress = false;
};

struct EpisodeSummary {
  double episode_return = 0;
  bool success = false;    // success at any step, as ERL-VLM scores it
  int first_success = -1;  // the first step with success, or -1
  int length = 0;
  double final_progress = 0;
};

struct RolloutSummary {
  std::vector<EpisodeSummary> episodes;
  double success_rate() const;
  double mean_return() const;
};

RolloutSummary run_rollouts(Env& env, const RolloutOptions& options);

}  // namespace erlvlm::env
