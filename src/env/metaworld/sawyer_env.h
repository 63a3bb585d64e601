#pragma once
// MetaWorld's SawyerXYZEnv on the MuJoCo C API: the mocap-driven hand, frame skip, the
// 39-value observation, resets (fixed or randomised), and the flat simulator state.
// Task specifics come from a SawyerTask.
#include <memory>
#include <random>

#include "../render/renderer.h"
#include "sawyer_task.h"

namespace erlvlm::env::metaworld {

struct SawyerOptions {
  StartMode start = StartMode::Fixed;
  std::string assets = "builtin";  // or "metaworld:DIR"
  int image_size = 224;
  // RL-VLM-F's frames: render at render_size (0: image_size), cut the square crop {top, left,
  // size} out of it (empty: none), then resize to image_size.
  int render_size = 0;
  std::vector<int> crop;
  RenderQuality render_quality = RenderQuality::fast();
  int max_episode_steps = 500;
  std::string camera;  // empty: the task's ERL-VLM camera
};

// Loads the task's scene: the project's built-in MJCF, or MetaWorld's asset folder.
mjModel* load_sawyer_model(const SawyerTask& task, const std::string& assets);

class SawyerEnv : public Env {
 public:
  static constexpr int kObsSize = 39;
  static constexpr int kActionSize = 4;
  static constexpr int kFrameSkip = 5;

  SawyerEnv(std::unique_ptr<SawyerTask> task, const SawyerOptions& options);
  ~SawyerEnv() override;

  const std::string& task() const override { return task_->name(); }
  const Space& observation_space() const override { return observation_space_; }
  const Space& action_space() const override { return action_space_; }
  int max_episode_steps() const override { return options_.max_episode_steps; }
  int elapsed_steps() const override { return path_length_; }

  const std::vector<double>& reset(std::optional<uint64_t> seed = std::nullopt) override;
  const StepResult& step(const std::vector<double>& action) override;
  Image render() override;
  std::vector<double> state() const override;
  void set_state(const std::vector<double>& state) override;
  std::vector<double> expert_action(const std::vector<double>& observation) const override;

  // For tests and benchmarks.
  const SawyerSim& sim() const { return sim_; }
  const Space& reset_space() const { return task_->reset_space(options_.start); }

 private:
  int render_size() const { return options_.render_size > 0 ? options_.render_size : options_.image_size; }
  void set_mocap_pose(const double* pos);
  void compute_observation(double* obs);
  void clip_observation(double* obs) const;
  size_t state_size() const;

  std::unique_ptr<SawyerTask> task_;
  SawyerOptions options_;
  SawyerSim sim_;
  std::unique_ptr<Renderer> renderer_;  // created on the first render()
  Space observation_space_, action_space_;
  std::mt19937_64 rng_;
  int path_length_ = 0;
  bool needs_reset_ = true;
  double previous_frame_[18] = {};  // obs[0:18] of the previous step (frame stacking)
  std::vector<double> reset_observation_;
  std::vector<double> render_scratch_;  // qpos and mocap_quat kept across render()
  StepResult result_;
};

}  // namespace erlvlm::env::metaworld
