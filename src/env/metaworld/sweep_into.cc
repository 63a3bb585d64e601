// sweep-into-v2: push the green cube into the hole in the table (TASKS.md 3.2).
#include "builtin_scenes.h"
#include "reward_utils.h"

namespace erlvlm::env::metaworld {
namespace {

constexpr double kTargetRadius = 0.06;  // ERL-VLM's value (upstream 0.05)
const CagingParams kCaging{0.02, 0.02 + 0.005, 0.01};

class SweepIntoTask : public SawyerTask {
 public:
  SweepIntoTask() : SawyerTask({"sweep-into", "sawyer_table_with_hole.xml", builtin_sweep_into_scene,
                                 {0, 0.53, 0.05}, {0, 0.6, 0.2},
                                 // cube xyz, then a goal part MetaWorld draws but never uses
                                 {{0, 0.65, 0.02, 0, 0.84, 0.02}, {0, 0.65, 0.02, 0, 0.84, 0.02}},
                                 {{-0.1, 0.6, 0.02, -0.001, 0.8399, 0.0199}, {0.1, 0.7, 0.02, 0.001, 0.8401, 0.0201}}}) {}

  void bind(const mjModel* m) override {
    obj_body_ = require_id(m, mjOBJ_BODY, "obj");
    obj_geom_ = require_id(m, mjOBJ_GEOM, "objGeom");
    left_pad_geom_ = require_id(m, mjOBJ_GEOM, "leftpad_geom");
    right_pad_geom_ = require_id(m, mjOBJ_GEOM, "rightpad_geom");
  }

  void place(SawyerSim& sim, const std::function<std::vector<double>()>& draw) const override {
    sim.target = {0, 0.84, 0.02};
    // The cube starts inside the raised table top; the hand reset pushes it up onto the top,
    // and the height it settles at is kept (TASKS.md 3.2).
    const double settled_z = sim.d->xpos[3 * obj_body_ + 2];
    std::vector<double> v = draw();
    while (std::hypot(v[0] - sim.target[0], v[1] - sim.target[1]) < 0.15) v = draw();
    sim.obj_init = {v[0], v[1], settled_z};
    sim.place_free_object(obj_body_, sim.obj_init);
  }

  void apply_model_edits(SawyerSim&) const override {}

  void object_pose(const SawyerSim& sim, double* pos, double* quat) const override {
    for (int i = 0; i < 3; ++i) pos[i] = sim.d->xpos[3 * obj_body_ + i];
    matrix_to_xyzw(sim.d->geom_xmat + 9 * obj_geom_, quat);
  }

  double evaluate(const SawyerSim& sim, const double* obs, StepInfo& info) const override {
    const Vec3 obj = vec3(obs + 4);
    const Vec3 hole = {sim.target[0], sim.target[1], obj[2]};  // only the xy distance counts
    const double distance = norm3(sub3(obj, hole));
    const double distance_init = norm3(sub3(sim.obj_init, hole));
    const double in_place = tolerance(distance, 0, kTargetRadius, distance_init);
    const double grasp = caging_reward(sim, obj, kCaging);
    const double reward = distance < kTargetRadius ? 10.0 : 2 * grasp + 6 * hamacher(grasp, in_place);

    info.success = distance <= kTargetRadius;
    info.near_object = norm3(sub3(obj, sim.tcp())) <= 0.03;
    info.grasp_success = touching_both_pads(sim) && obs[3] > 0;
    info.grasp_reward = grasp;
    info.in_place_reward = in_place;
    info.obj_to_target = distance;
    info.unscaled_reward = reward;
    info.progress = -distance;
    return reward;
  }

  void expert(const SawyerSim& sim, const double* obs, double* action) const override {
    const double* hand = obs;
    const double* cube = obs + 4;
    const Vec3 push_point = {cube[0] - 0.005, cube[1], cube[2] + 0.01};
    Vec3 to;
    if (std::hypot(hand[0] - push_point[0], hand[1] - push_point[1]) > 0.04) {
      to = add3(push_point, {0, 0, 0.3});
    } else if (std::abs(hand[2] - push_point[2]) > 0.04) {
      to = push_point;
    } else {
      to = sim.target;  // the policy needs the true goal, which the observation hides
    }
    move_towards(hand, to, 25, action);
    const bool far = std::hypot(hand[0] - cube[0], hand[1] - cube[1]) > 0.04 ||
                     std::abs(hand[2] - cube[2]) > 0.15;
    action[3] = far ? -1.0 : 0.7;
  }

 private:
  // MetaWorld's touching(): positive summed contact force between the cube and each pad.
  bool touching_both_pads(const SawyerSim& sim) const {
    double left = 0, right = 0;
    for (int i = 0; i < sim.d->ncon; ++i) {
      const mjContact& c = sim.d->contact[i];
      if (c.efc_address < 0) continue;
      const bool with_obj = c.geom1 == obj_geom_ || c.geom2 == obj_geom_;
      if (!with_obj) continue;
      const int other = c.geom1 == obj_geom_ ? c.geom2 : c.geom1;
      const double force = sim.d->efc_force[c.efc_address];
      if (other == left_pad_geom_) left += force;
      if (other == right_pad_geom_) right += force;
    }
    return left > 0 && right > 0;
  }

  int obj_body_ = -1, obj_geom_ = -1, left_pad_geom_ = -1, right_pad_geom_ = -1;
};

}  // namespace

std::unique_ptr<SawyerTask> make_sweep_into_task() { return std::make_unique<SweepIntoTask>(); }

}  // namespace erlvlm::env::metaworld
