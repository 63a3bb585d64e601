#include "sawyer_env.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "erlvlm/core/error.h"

namespace erlvlm::env::metaworld {
namespace {

constexpr int kHandResetSteps = 50;    // MetaWorld's _reset_hand: 50 env steps of 5 substeps
constexpr double kActionScale = 0.01;  // metres of mocap motion per unit action per step
const double kMocapLow[3] = {-0.5, 0.40, 0.05};
const double kMocapHigh[3] = {0.5, 1.0, 0.5};
// The hand's orientation: +90 degrees about world y, fingers closing along y. MuJoCo
// normalises this quaternion in place.
const double kHandQuat[4] = {1, 0, 1, 0};
const double kHandObsLow[3] = {-0.525, 0.348, -0.0525};
const double kHandObsHigh[3] = {0.525, 1.025, 0.7};

double clip(double v, double lo, double hi) { return std::min(std::max(v, lo), hi); }

}  // namespace

int require_id(const mjModel* m, mjtObj type, const char* name) {
  const int id = mj_name2id(m, type, name);
  if (id < 0) throw Error(std::string("scene has no ") + mju_type2Str(type) + " named '" + name + "'");
  return id;
}

Vec3 SawyerSim::tcp() const {
  const double* r = d->site_xpos + 3 * right_tip_site;
  const double* l = d->site_xpos + 3 * left_tip_site;
  return {(r[0] + l[0]) / 2, (r[1] + l[1]) / 2, (r[2] + l[2]) / 2};
}

void SawyerSim::place_free_object(int body, const Vec3& p) const {
  const int joint = m->body_jntadr[body];
  if (joint < 0 || m->jnt_type[joint] != mjJNT_FREE)
    throw Error(std::string("body '") + mj_id2name(m, mjOBJ_BODY, body) + "' has no free joint");
  for (int i = 0; i < 3; ++i) d->qpos[m->jnt_qposadr[joint] + i] = p[i];
  for (int i = 0; i < 6; ++i) d->qvel[m->jnt_dofadr[joint] + i] = 0;
  mj_forward(m, d);
}

SawyerEnv::SawyerEnv(std::unique_ptr<SawyerTask> task, const SawyerOptions& options)
    : task_(std::move(task)), options_(options) {
  if (options_.max_episode_steps < 1)
    throw Error("max_episode_steps must be at least 1, got " + std::to_string(options_.max_episode_steps));
  if (options_.camera.empty()) options_.camera = task_->camera();
  sim_.m = load_sawyer_model(*task_, options_.assets);
  sim_.d = mj_makeData(sim_.m);
  mjModel* m = sim_.m;
  try {
    sim_.hand_body = require_id(m, mjOBJ_BODY, "hand");
    sim_.left_pad_body = require_id(m, mjOBJ_BODY, "leftpad");
    sim_.right_pad_body = require_id(m, mjOBJ_BODY, "rightpad");
    sim_.left_claw_body = require_id(m, mjOBJ_BODY, "leftclaw");
    sim_.right_claw_body = require_id(m, mjOBJ_BODY, "rightclaw");
    sim_.right_tip_site = require_id(m, mjOBJ_SITE, "rightEndEffector");
    sim_.left_tip_site = require_id(m, mjOBJ_SITE, "leftEndEffector");
    if (m->nmocap != 1 || m->nu != 2 || m->nq < 10)
      throw Error("scene for " + task_->name() + " is not a Sawyer XYZ scene (needs 1 mocap body, 2 actuators)");
    require_id(m, mjOBJ_CAMERA, options_.camera.c_str());
    task_->bind(m);
  } catch (...) {
    mj_deleteData(sim_.d);
    mj_deleteModel(sim_.m);
    throw;
  }

  // Make the mocap frame the hand frame: zero anchor and relative pose, unit torque scale.
  for (int e = 0; e < m->neq; ++e) {
    if (m->eq_type[e] != mjEQ_WELD) continue;
    mjtNum* data = m->eq_data + mjNEQDATA * e;
    std::fill(data, data + mjNEQDATA, 0.0);
    data[6] = 1;   // relative quaternion (1, 0, 0, 0)
    data[10] = 1;  // torque scale
  }
  mj_forward(m, sim_.d);
  sim_.init_left_pad = sim_.body_pos(sim_.left_pad_body);
  sim_.init_right_pad = sim_.body_pos(sim_.right_pad_body);

  const double inf = std::numeric_limits<double>::infinity();
  observation_space_.low.assign(kObsSize, -inf);
  observation_space_.high.assign(kObsSize, inf);
  for (int frame : {0, 18}) {
    for (int i = 0; i < 3; ++i) {
      observation_space_.low[frame + i] = kHandObsLow[i];
      observation_space_.high[frame + i] = kHandObsHigh[i];
    }
    observation_space_.low[frame + 3] = -1;
    observation_space_.high[frame + 3] = 1;
  }
  for (int i = 36; i < 39; ++i) observation_space_.low[i] = observation_space_.high[i] = 0;  // hidden goal
  action_space_.low.assign(kActionSize, -1);
  action_space_.high.assign(kActionSize, 1);
  result_.observation.assign(kObsSize, 0);
  reset_observation_.assign(kObsSize, 0);
}

SawyerEnv::~SawyerEnv() {
  renderer_.reset();
  mj_deleteData(sim_.d);
  mj_deleteModel(sim_.m);
}

void SawyerEnv::set_mocap_pose(const double* pos) {
  std::memcpy(sim_.d->mocap_pos, pos, 3 * sizeof(double));
  std::memcpy(sim_.d->mocap_quat, kHandQuat, 4 * sizeof(double));
}

const std::vector<double>& SawyerEnv::reset(std::optional<uint64_t> seed) {
  if (seed) rng_.seed(*seed);
  mjModel* m = sim_.m;
  mjData* d = sim_.d;
  path_length_ = 0;
  mj_resetData(m, d);

  const Vec3& hand_init = task_->hand_init(options_.start);
  for (int i = 0; i < kHandResetSteps; ++i) {
    set_mocap_pose(hand_init.data());
    d->ctrl[0] = -1;  // open
    d->ctrl[1] = 1;
    for (int k = 0; k < kFrameSkip; ++k) mj_step(m, d);
  }
  sim_.init_tcp = sim_.tcp();  // read as the last substep left it, like MetaWorld

  const Space& space = task_->reset_space(options_.start);
  auto draw = [this, &space] {
    std::vector<double> v(space.size());
    for (size_t i = 0; i < v.size(); ++i) {
      const double u = static_cast<double>(rng_() >> 11) * 0x1.0p-53;  // uniform in [0, 1)
      v[i] = space.low[i] + u * (space.high[i] - space.low[i]);
    }
    return v;
  };
  task_->place(sim_, draw);

  compute_observation(reset_observation_.data());
  // Both frames of the first observation are the current one; it is not clipped.
  std::copy(reset_observation_.begin(), reset_observation_.begin() + 18, reset_observation_.begin() + 18);
  needs_reset_ = false;
  return reset_observation_;
}

void SawyerEnv::compute_observation(double* obs) {
  const mjData* d = sim_.d;
  std::memcpy(obs, d->xpos + 3 * sim_.hand_body, 3 * sizeof(double));
  const Vec3 right = sim_.body_pos(sim_.right_claw_body), left = sim_.body_pos(sim_.left_claw_body);
  obs[3] = clip(std::hypot(right[0] - left[0], right[1] - left[1], right[2] - left[2]) / 0.1, 0, 1);
  task_->object_pose(sim_, obs + 4, obs + 7);
  std::fill(obs + 11, obs + 18, 0.0);  // no second object
  std::memcpy(obs + 18, previous_frame_, 18 * sizeof(double));
  std::fill(obs + 36, obs + 39, 0.0);  // the goal is hidden, as in ERL-VLM
  std::memcpy(previous_frame_, obs, 18 * sizeof(double));
}

void SawyerEnv::clip_observation(double* obs) const {
  for (int i = 0; i < kObsSize; ++i)
    obs[i] = clip(obs[i], observation_space_.low[i], observation_space_.high[i]);
}

const StepResult& SawyerEnv::step(const std::vector<double>& action) {
  if (action.size() != kActionSize)
    throw Error("action for " + task_->name() + " must have 4 values, got " + std::to_string(action.size()));
  for (size_t i = 0; i < action.size(); ++i)
    if (!std::isfinite(action[i]))
      throw Error("action component " + std::to_string(i) + " is not a finite number");
  if (needs_reset_) throw Error("step() called before reset()");
  if (path_length_ >= options_.max_episode_steps)
    throw Error("episode is over after " + std::to_string(path_length_) + " steps: call reset()");

  mjData* d = sim_.d;
  double a[kActionSize];
  for (int i = 0; i < kActionSize; ++i) a[i] = clip(action[i], -1, 1);
  double mocap[3];
  for (int i = 0; i < 3; ++i) mocap[i] = clip(d->mocap_pos[i] + kActionScale * a[i], kMocapLow[i], kMocapHigh[i]);
  set_mocap_pose(mocap);
  d->ctrl[0] = a[3];
  d->ctrl[1] = -a[3];
  for (int k = 0; k < kFrameSkip; ++k) mj_step(sim_.m, d);
  ++path_length_;

  // No mj_forward here: like MetaWorld, observe the kinematics the last substep computed.
  double* obs = result_.observation.data();
  compute_observation(obs);
  clip_observation(obs);
  result_.info = StepInfo{};
  result_.reward = task_->evaluate(sim_, obs, result_.info);
  result_.terminated = false;
  result_.truncated = path_length_ >= options_.max_episode_steps;
  return result_;
}

Image SawyerEnv::render() {
  if (!renderer_)
    renderer_ = std::make_unique<Renderer>(sim_.m, render_size(), render_size(), options_.render_quality, options_.camera);
  // Draw the current qpos (not the one-substep-stale kinematics the observation reads), so
  // that set_state() + render() reproduces the frame exactly. mj_kinematics re-normalises
  // quaternions in qpos and mocap_quat in place, which would change the next step in the
  // last bits; they are restored so that rendering never alters a trajectory.
  const mjModel* m = sim_.m;
  mjData* d = sim_.d;
  render_scratch_.assign(d->qpos, d->qpos + m->nq);
  render_scratch_.insert(render_scratch_.end(), d->mocap_quat, d->mocap_quat + 4 * m->nmocap);
  mj_kinematics(m, d);
  mj_comPos(m, d);
  mj_camlight(m, d);
  Image image = renderer_->render(m, d);
  std::memcpy(d->qpos, render_scratch_.data(), m->nq * sizeof(double));
  std::memcpy(d->mocap_quat, render_scratch_.data() + m->nq, 4 * m->nmocap * sizeof(double));
  if (!options_.crop.empty()) image = crop_square(image, options_.crop[0], options_.crop[1], options_.crop[2]);
  if (image.width != options_.image_size) image = resize_image(image, options_.image_size, options_.image_size);
  return image;
}

// Layout: path length, time, qpos, qvel, act, ctrl, mocap_pos, mocap_quat, qacc_warmstart,
// previous observation frame (18), init_tcp, obj_init, target.
size_t SawyerEnv::state_size() const {
  const mjModel* m = sim_.m;
  return 2 + m->nq + 2 * m->nv + m->na + m->nu + 7 * m->nmocap + 18 + 9;
}

std::vector<double> SawyerEnv::state() const {
  const mjModel* m = sim_.m;
  const mjData* d = sim_.d;
  std::vector<double> s;
  s.reserve(state_size());
  auto put = [&s](const double* p, int n) { s.insert(s.end(), p, p + n); };
  s.push_back(path_length_);
  s.push_back(d->time);
  put(d->qpos, m->nq);
  put(d->qvel, m->nv);
  put(d->act, m->na);
  put(d->ctrl, m->nu);
  put(d->mocap_pos, 3 * m->nmocap);
  put(d->mocap_quat, 4 * m->nmocap);
  put(d->qacc_warmstart, m->nv);
  put(previous_frame_, 18);
  for (const Vec3* v : {&sim_.init_tcp, &sim_.obj_init, &sim_.target}) put(v->data(), 3);
  return s;
}

void SawyerEnv::set_state(const std::vector<double>& s) {
  if (s.size() != state_size())
    throw Error("state for " + task_->name() + " must have " + std::to_string(state_size()) +
                " values, got " + std::to_string(s.size()));
  const mjModel* m = sim_.m;
  mjData* d = sim_.d;
  const double* p = s.data();
  auto take = [&p](double* out, int n) {
    std::memcpy(out, p, n * sizeof(double));
    p += n;
  };
  const double length = *p++;
  if (!(length >= 0 && length <= options_.max_episode_steps))
    throw Error("state's step count " + std::to_string(length) + " is outside this env's episode");
  path_length_ = static_cast<int>(length);
  d->time = *p++;
  take(d->qpos, m->nq);
  take(d->qvel, m->nv);
  take(d->act, m->na);
  take(d->ctrl, m->nu);
  take(d->mocap_pos, 3 * m->nmocap);
  take(d->mocap_quat, 4 * m->nmocap);
  const double* warmstart = p;
  p += m->nv;
  take(previous_frame_, 18);
  for (Vec3* v : {&sim_.init_tcp, &sim_.obj_init, &sim_.target}) take(v->data(), 3);
  task_->apply_model_edits(sim_);
  mj_forward(m, d);
  // After mj_forward, which may overwrite it: the solver's warm start makes the
  // continuation bit-identical to the original run.
  std::memcpy(d->qacc_warmstart, warmstart, m->nv * sizeof(double));
  needs_reset_ = false;
}

std::vector<double> SawyerEnv::expert_action(const std::vector<double>& observation) const {
  if (observation.size() != kObsSize)
    throw Error("observation for " + task_->name() + " must have 39 values, got " +
                std::to_string(observation.size()));
  std::vector<double> action(kActionSize);
  task_->expert(sim_, observation.data(), action.data());
  return action;
}

}  // namespace erlvlm::env::metaworld
