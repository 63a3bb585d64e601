#pragma once
// The loop's settings, typed: read once from a resolved Config (train_config_schema) so that the
// loop never looks a key up by name. A resume reads them again from the config it was given
// (it may lengthen the schedule, raise the budget, change evaluation).
#include <cstdint>
#include <string>

#include "erlvlm/core/config.h"
#include "erlvlm/rl/sac.h"

namespace erlvlm::train {

// None: the no-feedback control (PEBBLE's unsupervised phase, then SAC on zero reward).
// ClipScore, RoboClip: the similarity-score baselines (docs/SIMILARITY.md), no teacher.
enum class Method { ErlVlm, Rbrl, RlVlmF, EnvReward, None, ClipScore, RoboClip };
Method method_from(const std::string& name);

// The affine map from the reward model's output to the buffer's reward (reward_normalize): the
// rating objective sees per-batch min-max normalised returns only, so nothing else sets a scale.
// Buffer: standardised over the buffer at each relabelling (drifts with the policy's success
// share). Rated: the model's mean over the rated frames of the lowest class present -> 0 and of
// the highest -> 1, set at each relabelling (tied to what the ratings say, not to the buffer).
enum class RewardScale { Raw, Buffer, Rated };
RewardScale reward_scale_from(const std::string& name);

// The run's random streams, each from its own seed derived from the run's `seed`. The numbers
// are the ones earlier versions used, so a run's streams (and results) stay as they were.
enum class Stream : uint64_t { SeedActions = 1, SegmentSampling = 2, Agent = 3, RewardInit = 4, RewardFit = 5 };
uint64_t derive_seed(uint64_t seed, Stream stream);
// Each feedback session's fit and synthetic teacher have their own seed, so that a resumed run
// hears the same answers and fits the same reward as an uninterrupted one.
uint64_t session_fit_seed(uint64_t seed, int64_t session);
int64_t session_teacher_seed(int64_t teacher_seed, int64_t session);
uint64_t training_episode_seed(uint64_t seed, int64_t episode);
uint64_t eval_episode_seed(uint64_t seed, int64_t episode);

// Algorithm 1's schedule (PEBBLE's): seed steps, unsupervised steps, then a feedback session every
// num_interact steps until max_feedback queries are spent.
struct Schedule {
  int64_t num_train_steps = 0, num_seed_steps = 0, num_unsup_steps = 0, num_interact = 1;
  int64_t reward_batch = 0, max_feedback = 0, reset_update = 0, knn_k = 5;
  bool reset_critic_each_session = false;

  int64_t first_feedback_step() const { return num_seed_steps + num_unsup_steps; }
  // The first session comes at first_feedback_step() for every method (env-reward relabels
  // there, none only resets the critic); later ones only for a learned reward with budget left.
  bool is_feedback_step(int64_t step, bool learned_reward, int64_t queries_spent) const;
  // This session's queries: reward_batch, or what is left of max_feedback.
  int64_t queries_to_ask(int64_t queries_spent) const;
};

struct LoopSettings {
  Method method = Method::ErlVlm;
  uint64_t seed = 0;
  int64_t teacher_seed = 0;
  Schedule schedule;
  int64_t image_size = 0, segment = 1, num_ratings = 3;
  int64_t query_pool_episodes = 0;  // 0: every stored step
  int64_t max_empty_sessions = 0;
  bool async_feedback = false;
  int64_t async_feedback_deadline = 0;  // steps; 0: the next session's step
  int64_t eval_frequency = 1, num_eval_episodes = 1, save_interval = 1;
  bool eval_learned_return = true;
  bool store_frames = true, compress_frames = false;
  RewardScale reward_scale = RewardScale::Raw;
  int64_t reward_infer_batch = 256;
  bool reward_infer_bf16 = false;
  double progress_goal = 0;
  bool show_progress = true;
  rl::SacSettings sac;

  // A reward model fitted to a teacher's answers.
  bool learned_reward() const {
    return method != Method::EnvReward && method != Method::None && !similarity_reward();
  }
  bool similarity_reward() const { return method == Method::ClipScore || method == Method::RoboClip; }
  // Each step's frame is rewarded by a model (the learned one or CLIP's score) in batches.
  bool frame_reward() const { return learned_reward() || method == Method::ClipScore; }
  // RoboCLIP: the episode's frames are scored at its end, the reward of its last step.
  bool episode_reward() const { return method == Method::RoboClip; }
  // The buffer's reward without a learned one: the task's (env-reward) or 0 (none).
  bool task_reward() const { return method == Method::EnvReward; }
  bool preferences() const { return method == Method::RlVlmF; }
};

LoopSettings loop_settings_from(const Config& config);

}  // namespace erlvlm::train
