// drawer-open-v2: pull the drawer out by its handle (TASKS.md 3.1).
#include "builtin_scenes.h"
#include "reward_utils.h"

namespace erlvlm::env::metaworld {
namespace {

constexpr double kMaxDist = 0.2;         // how far the target lies beyond the open drawer
constexpr double kHandleOffsetY = -0.16;  // handle relative to drawer_link's origin

class DrawerOpenTask : public SawyerTask {
 public:
  DrawerOpenTask() : SawyerTask({"drawer-open", "sawyer_drawer.xml", builtin_drawer_scene,
                                  // ERL-VLM starts the hand next to the handle, upstream higher
                                  {0, 0.75, 0.15}, {0, 0.6, 0.2},
                                  {{0, 0.9, 0}, {0, 0.9, 0}}, {{-0.1, 0.9, 0}, {0.1, 0.9, 0}}}) {}

  void bind(const mjModel* m) override {
    drawer_body_ = require_id(m, mjOBJ_BODY, "drawer");
    drawer_link_body_ = require_id(m, mjOBJ_BODY, "drawer_link");
    slide_qpos_ = m->jnt_qposadr[require_id(m, mjOBJ_JOINT, "goal_slidey")];
  }

  void place(SawyerSim& sim, const std::function<std::vector<double>()>& draw) const override {
    const std::vector<double> v = draw();
    sim.obj_init = {v[0], v[1], v[2]};
    sim.target = add3(sim.obj_init, {0, kHandleOffsetY - kMaxDist, 0.09});
    apply_model_edits(sim);
    mj_forward(sim.m, sim.d);
  }

  void apply_model_edits(SawyerSim& sim) const override {
    for (int i = 0; i < 3; ++i) sim.m->body_pos[3 * drawer_body_ + i] = sim.obj_init[i];
  }

  void object_pose(const SawyerSim& sim, double* pos, double* quat) const override {
    const double* link = sim.d->xpos + 3 * drawer_link_body_;
    pos[0] = link[0];
    pos[1] = link[1] + kHandleOffsetY;
    pos[2] = link[2];
    for (int i = 0; i < 4; ++i) quat[i] = sim.d->xquat[4 * drawer_link_body_ + i];  // (w,x,y,z)
  }

  double evaluate(const SawyerSim& sim, const double* obs, StepInfo& info) const override {
    const Vec3 hand = vec3(obs), handle = vec3(obs + 4);
    const double handle_error = norm3(sub3(handle, sim.target));
    const double opened = tolerance(handle_error, 0, 0.02, kMaxDist);

    // Reaching is measured with x and y weighted 3x, from the hand (not the TCP); its margin
    // is the distance from the TCP at reset to the closed handle.
    const Vec3 closed_handle = add3(sim.target, {0, kMaxDist, 0});
    auto weighted = [](const Vec3& v) { return Vec3{3 * v[0], 3 * v[1], v[2]}; };
    const double reach = norm3(weighted(sub3(handle, hand)));
    const double reach_init = norm3(weighted(sub3(closed_handle, sim.init_tcp)));
    const double caged = tolerance(reach, 0, 0.01, reach_init);

    const double reward = 5.0 * (caged + opened);
    info.success = handle_error <= 0.03;
    info.near_object = norm3(sub3(handle, hand)) <= 0.03;
    info.grasp_success = obs[3] > 0;
    info.grasp_reward = caged;
    info.in_place_reward = opened;
    info.obj_to_target = handle_error;
    info.unscaled_reward = reward;
    info.progress = -sim.d->qpos[slide_qpos_];  // how far the drawer is pulled out (m)
    return reward;
  }

  void expert(const SawyerSim&, const double* obs, double* action) const override {
    const double* hand = obs;
    const Vec3 grip_point = {obs[4], obs[5], obs[6] - 0.02};
    Vec3 to;
    double gain = 4;
    if (std::hypot(hand[0] - grip_point[0], hand[1] - grip_point[1]) > 0.06) {
      to = add3(grip_point, {0, 0, 0.3});  // get above the handle
    } else if (std::abs(hand[2] - grip_point[2]) > 0.04) {
      to = grip_point;  // drop onto it
    } else {
      to = add3(grip_point, {0, -0.06, 0});  // drag it towards the robot
      gain = 50;
    }
    move_towards(hand, to, gain, action);
    action[3] = -1;  // open fingers hook the bar from above
  }

 private:
  int drawer_body_ = -1, drawer_link_body_ = -1, slide_qpos_ = -1;
};

}  // namespace

std::unique_ptr<SawyerTask> make_drawer_open_task() { return std::make_unique<DrawerOpenTask>(); }

}  // namespace erlvlm::env::metaworld
