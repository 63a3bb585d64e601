// soccer-v2: push the ball into the goal (TASKS.md 3.3).
#include "builtin_scenes.h"
#include "reward_utils.h"

namespace erlvlm::env::metaworld {
namespace {

constexpr double kTargetRadius = 0.07;
const CagingParams kCaging{0.013, 0.013 + 0.01, 0.005};

class SoccerTask : public SawyerTask {
 public:
  SoccerTask() : SawyerTask({"soccer", "sawyer_soccer.xml", builtin_soccer_scene, {0, 0.56, 0.05}, {0, 0.6, 0.2},
                              // ball xyz, then goal xyz
                              {{0, 0.65, 0.03, 0, 0.85, 0}, {0, 0.65, 0.03, 0, 0.85, 0}},
                              {{-0.1, 0.6, 0.03, -0.1, 0.8, 0}, {0.1, 0.7, 0.03, 0.1, 0.9, 0}}}) {}

  void bind(const mjModel* m) override {
    ball_body_ = require_id(m, mjOBJ_BODY, "soccer_ball");
    goal_body_ = require_id(m, mjOBJ_BODY, "goal_whole");
  }

  void place(SawyerSim& sim, const std::function<std::vector<double>()>& draw) const override {
    std::vector<double> v = draw();
    while (std::hypot(v[0] - v[3], v[1] - v[4]) < 0.15) v = draw();
    sim.target = {v[3], v[4], v[5]};
    sim.obj_init = {v[0], v[1], 0.03};  // MetaWorld keeps the initial ball height
    apply_model_edits(sim);
    sim.place_free_object(ball_body_, sim.obj_init);
  }

  void apply_model_edits(SawyerSim& sim) const override {
    for (int i = 0; i < 3; ++i) sim.m->body_pos[3 * goal_body_ + i] = sim.target[i];
  }

  void object_pose(const SawyerSim& sim, double* pos, double* quat) const override {
    for (int i = 0; i < 3; ++i) pos[i] = sim.d->xpos[3 * ball_body_ + i];
    matrix_to_xyzw(sim.d->xmat + 9 * ball_body_, quat);
  }

  double evaluate(const SawyerSim& sim, const double* obs, StepInfo& info) const override {
    const Vec3 ball = vec3(obs + 4);
    auto weighted = [](const Vec3& v) { return Vec3{3 * v[0], v[1], v[2]}; };
    const double to_target = norm3(weighted(sub3(ball, sim.target)));
    // The margin is how far the ball has moved so far, so in_place stays ~0 until it moves.
    const double moved = norm3(weighted(sub3(ball, sim.obj_init)));
    double in_place = tolerance(to_target, 0, kTargetRadius, moved);
    const double goal_line = sim.target[1] - 0.1;
    if (ball[1] > goal_line && std::abs(ball[0] - sim.target[0]) > 0.10)  // past the line, wide
      in_place = std::clamp(in_place - 2 * (ball[1] - goal_line) / (1 - goal_line), 0.0, 1.0);
    const double grasp = caging_reward(sim, ball, kCaging);
    const double reward = to_target < kTargetRadius ? 10.0 : 3 * grasp + 6.5 * in_place;

    const double distance = norm3(sub3(ball, sim.target));
    info.success = distance <= kTargetRadius;
    info.near_object = norm3(sub3(ball, sim.tcp())) <= 0.03;
    // MetaWorld's contact test here is never called, so only the lift test remains.
    info.grasp_success = obs[3] > 0 && ball[2] - 0.02 > sim.obj_init[2];
    info.grasp_reward = grasp;
    info.in_place_reward = in_place;
    info.obj_to_target = distance;
    info.unscaled_reward = reward;
    info.progress = -distance;
    return reward;
  }

  void expert(const SawyerSim& sim, const double* obs, double* action) const override {
    const double* hand = obs;
    const Vec3 ball = {obs[4], obs[5], obs[6] + 0.03};
    const double goal_x = sim.target[0];
    const double height = std::hypot(hand[0] - ball[0], hand[1] - ball[1]) < 0.02 ? 0.1 : 0.03;
    Vec3 push_point = add3(ball, {0, -0.03, 0});  // behind the ball
    if (ball[0] - goal_x < -0.05) push_point = add3(ball, {-0.03, 0, 0});
    else if (ball[0] - goal_x > 0.05) push_point = add3(ball, {0.03, 0, 0});
    push_point[2] = height;
    const double dist = norm3(sub3(vec3(hand), push_point));
    move_towards(hand, dist > 0.01 ? push_point : ball, 25, action);
    action[3] = 1;  // a closed fist
  }

 private:
  int ball_body_ = -1, goal_body_ = -1;
};

}  // namespace

std::unique_ptr<SawyerTask> make_soccer_task() { return std::make_unique<SoccerTask>(); }

}  // namespace erlvlm::env::metaworld
