#pragma once
// Simulated environments in the Gymnasium spirit: reset / step / render, with bounded spaces,
// and the simulator state as a flat vector so a frame can be re-rendered later
// (set_state + render reproduces the image render gave at that state).
//
// The environments are the three MetaWorld v2 tasks of the ERL-VLM paper (sweep-into,
// drawer-open, soccer), reimplemented on the MuJoCo C API; see docs/ENV.md.
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "erlvlm/core/config.h"
#include "erlvlm/core/image.h"

namespace erlvlm::env {

// A box in R^n; a component is unbounded when its bound is +-infinity.
struct Space {
  std::vector<double> low, high;
  size_t size() const { return low.size(); }
};

// What a step reports besides the observation and reward. Mirrors MetaWorld's info dict,
// plus the ground-truth task progress the paper plots.
struct StepInfo {
  bool success = false;      // the task's success test holds at this step
  double progress = 0;       // ground-truth progress (per task; larger is better)
  double near_object = 0;    // 1 when the hand is near the object
  double grasp_success = 0;  // MetaWorld's grasp flag
  double grasp_reward = 0;   // reward components, before scaling
  double in_place_reward = 0;
  double obj_to_target = 0;  // object-to-target distance (m)
  double unscaled_reward = 0;
};

struct StepResult {
  std::vector<double> observation;
  double reward = 0;
  bool terminated = false;  // never true for the MetaWorld tasks
  bool truncated = false;   // the episode reached max_episode_steps
  StepInfo info;
};

class Env {
 public:
  virtual ~Env() = default;

  virtual const std::string& task() const = 0;
  virtual const Space& observation_space() const = 0;
  virtual const Space& action_space() const = 0;
  virtual int max_episode_steps() const = 0;
  virtual int elapsed_steps() const = 0;

  // Starts an episode. A seed re-seeds the start-state generator (used by init=random);
  // without one the generator continues.
  virtual const std::vector<double>& reset(std::optional<uint64_t> seed = std::nullopt) = 0;
  // The returned reference stays valid until the next reset or step (no per-step allocation).
  // Throws Error for an action of the wrong size, a NaN component, or a step past the end.
  virtual const StepResult& step(const std::vector<double>& action) = 0;
  // The current frame from the configured camera, top row first.
  virtual Image render() = 0;

  // The complete simulator and episode state as a flat vector, and back.
  virtual std::vector<double> state() const = 0;
  virtual void set_state(const std::vector<double>& state) = 0;

  // The task's scripted expert (MetaWorld's policy) for an observation of this env.
  virtual std::vector<double> expert_action(const std::vector<double>& observation) const = 0;
};

// Task names in canonical form ("sweep-into", "drawer-open", "soccer").
std::vector<std::string> task_names();
// Accepts the canonical name or the same with "-v2"; throws Error naming the unknown task.
std::string canonical_task_name(const std::string& name);

// StepInfo::progress of a finished task (the presets' progress_goal), and progress rescaled to
// [0, 1] between an episode's start value and that goal: the synthetic teacher's and the plots' scale.
double task_progress_goal(const std::string& task);
double episode_progress(double progress, double start, double goal);

// Keys: task, init, assets, image_size, render_quality, render_size, render_crop, max_episode_steps, camera.
ConfigSchema env_config_schema();
std::unique_ptr<Env> make_env(const Config& config);

}  // namespace erlvlm::env
