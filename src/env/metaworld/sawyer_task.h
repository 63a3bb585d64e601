#pragma once
// The interface between the shared Sawyer base (sawyer_env.cc) and one MetaWorld task
// (drawer_open.cc, sweep_into.cc, soccer.cc). A task owns its reset ranges, object placement,
// object observation, reward, success test, progress measure and scripted expert.
#include <mujoco/mujoco.h>

#include <array>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "erlvlm/env/env.h"

namespace erlvlm::env::metaworld {

using Vec3 = std::array<double, 3>;

// Random: MetaWorld's hand start and object ranges. RandomObjects: ERL-VLM's hand start with
// MetaWorld's object ranges, so episodes differ while the hand stays where exploration finds the task.
enum class StartMode { Fixed, Random, RandomObjects };

// The slice of the simulation and episode that task code reads. Positions are world frame.
struct SawyerSim {
  mjModel* m = nullptr;
  mjData* d = nullptr;
  int hand_body = -1, left_pad_body = -1, right_pad_body = -1;
  int left_claw_body = -1, right_claw_body = -1;
  int right_tip_site = -1, left_tip_site = -1;  // rightEndEffector, leftEndEffector
  // Pad positions in the qpos0 pose, measured once at construction (caging reward constants).
  Vec3 init_left_pad{}, init_right_pad{};
  // Per-episode constants, set at reset (and restored by set_state).
  Vec3 init_tcp{}, obj_init{}, target{};

  Vec3 body_pos(int body) const { return {d->xpos[3 * body], d->xpos[3 * body + 1], d->xpos[3 * body + 2]}; }
  // Midpoint of the two fingertip sites.
  Vec3 tcp() const;
  // Moves the free joint of `body` to position p (keeping its orientation) with zero
  // velocity, then mj_forward.
  void place_free_object(int body, const Vec3& p) const;
};

// What distinguishes the tasks as data: names, scenes and start states.
struct TaskSpec {
  std::string name;               // canonical, e.g. "drawer-open"
  std::string metaworld_xml;      // file name inside assets/sawyer_xyz/
  std::string (*builtin_xml)();   // the project's own scene, as MJCF text
  Vec3 hand_init_fixed;           // ERL-VLM's start (fixed)
  Vec3 hand_init_random;          // upstream MetaWorld's start (init=random)
  // Bounds of MetaWorld's reset vector; low == high in ERL-VLM's fixed start.
  Space reset_fixed, reset_random;
};

class SawyerTask {
 public:
  explicit SawyerTask(TaskSpec spec) : spec_(std::move(spec)) {}
  virtual ~SawyerTask() = default;
  const std::string& name() const { return spec_.name; }
  const std::string& metaworld_xml() const { return spec_.metaworld_xml; }
  std::string builtin_xml() const { return spec_.builtin_xml(); }
  std::string camera() const { return name() + "-v2"; }  // ERL-VLM's camera for the task
  const Vec3& hand_init(StartMode mode) const {
    return mode == StartMode::Random ? spec_.hand_init_random : spec_.hand_init_fixed;
  }
  const Space& reset_space(StartMode mode) const {
    return mode == StartMode::Fixed ? spec_.reset_fixed : spec_.reset_random;
  }

  // Resolves the task's body, joint and geom ids; throws Error if the model lacks one.
  virtual void bind(const mjModel* m) = 0;
  // Places the objects after the hand reset; sets sim.obj_init and sim.target; ends with
  // mj_forward. `draw` returns a fresh reset vector.
  virtual void place(SawyerSim& sim, const std::function<std::vector<double>()>& draw) const = 0;
  // Re-applies the model edits that follow from obj_init / target (after set_state).
  virtual void apply_model_edits(SawyerSim& sim) const = 0;
  // Object position (3) and quaternion (4, in the task's convention) for the observation.
  virtual void object_pose(const SawyerSim& sim, double* pos, double* quat) const = 0;
  // Reward and info (progress included) for the clipped observation `obs`.
  virtual double evaluate(const SawyerSim& sim, const double* obs, StepInfo& info) const = 0;
  // MetaWorld's scripted policy; reads the true goal from sim.target where it needs it.
  virtual void expert(const SawyerSim& sim, const double* obs, double* action) const = 0;

 private:
  TaskSpec spec_;
};

std::unique_ptr<SawyerTask> make_drawer_open_task();
std::unique_ptr<SawyerTask> make_sweep_into_task();
std::unique_ptr<SawyerTask> make_soccer_task();

// Id lookups that throw Error naming the missing element.
int require_id(const mjModel* m, mjtObj type, const char* name);

}  // namespace erlvlm::env::metaworld
