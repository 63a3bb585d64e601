#include "settings.h"

#include <algorithm>

#include "erlvlm/core/error.h"

namespace erlvlm::train {

Method method_from(const std::string& name) {
  if (name == "rl-vlm-f") return Method::RlVlmF;
  if (name == "env-reward") return Method::EnvReward;
  if (name == "rbrl") return Method::Rbrl;
  if (name == "erl-vlm") return Method::ErlVlm;
  if (name == "none") return Method::None;
  if (name == "clip-score") return Method::ClipScore;
  if (name == "roboclip") return Method::RoboClip;
  throw Error("internal: method " + name + " passed the schema");
}

RewardScale reward_scale_from(const std::string& name) {
  // true and false: the key's spellings before it had modes (older run directories resume).
  if (name == "buffer" || name == "true") return RewardScale::Buffer;
  if (name == "rated") return RewardScale::Rated;
  if (name == "none" || name == "false") return RewardScale::Raw;
  throw Error("internal: reward_normalize " + name + " passed the schema");
}

namespace {
constexpr uint64_t kSessionFitSeedStride = 104729, kSessionTeacherSeedStride = 7919;
constexpr uint64_t kEpisodeSeedStride = 1000003;
constexpr uint64_t kEvalSeedOffset = 500000;
}  // namespace

uint64_t derive_seed(uint64_t seed, Stream stream) { return seed * 7 + static_cast<uint64_t>(stream); }
uint64_t session_fit_seed(uint64_t seed, int64_t session) {
  return derive_seed(seed, Stream::RewardFit) + static_cast<uint64_t>(session) * kSessionFitSeedStride;
}
int64_t session_teacher_seed(int64_t teacher_seed, int64_t session) {
  return teacher_seed + session * static_cast<int64_t>(kSessionTeacherSeedStride);
}
uint64_t training_episode_seed(uint64_t seed, int64_t episode) {
  return seed * kEpisodeSeedStride + static_cast<uint64_t>(episode);
}
uint64_t eval_episode_seed(uint64_t seed, int64_t episode) {
  return seed * kEpisodeSeedStride + kEvalSeedOffset + static_cast<uint64_t>(episode);
}

bool Schedule::is_feedback_step(int64_t step, bool learned_reward, int64_t queries_spent) const {
  const int64_t first = first_feedback_step();
  if (step == first) return true;
  return step > first && learned_reward && (step - first) % num_interact == 0 && queries_spent < max_feedback;
}

int64_t Schedule::queries_to_ask(int64_t queries_spent) const {
  return std::min(reward_batch, max_feedback - queries_spent);
}

LoopSettings loop_settings_from(const Config& c) {
  LoopSettings s;
  s.method = method_from(c.get_string("method"));
  s.seed = static_cast<uint64_t>(c.get_int("seed"));
  s.teacher_seed = c.get_int("teacher.seed");
  Schedule& k = s.schedule;
  k.num_train_steps = c.get_int("num_train_steps");
  k.num_seed_steps = c.get_int("num_seed_steps");
  k.num_unsup_steps = c.get_int("num_unsup_steps");
  k.num_interact = c.get_int("num_interact");
  k.reward_batch = c.get_int("reward_batch");
  k.max_feedback = c.get_int("max_feedback");
  k.reset_update = c.get_int("reset_update");
  k.knn_k = c.get_int("knn_k");
  k.reset_critic_each_session = c.get_bool("reset_critic_each_session");
  s.image_size = c.get_int("image_size");
  s.segment = c.get_int("segment");
  s.num_ratings = c.get_int("num_ratings");
  s.query_pool_episodes = c.get_int("query_pool_episodes");
  s.max_empty_sessions = c.get_int("max_empty_sessions");
  s.async_feedback = c.get_bool("async_feedback");
  s.async_feedback_deadline = c.get_int("async_feedback_deadline");
  s.eval_frequency = c.get_int("eval_frequency");
  s.num_eval_episodes = c.get_int("num_eval_episodes");
  s.save_interval = c.get_int("save_interval");
  s.eval_learned_return = c.get_bool("eval_learned_return");
  s.store_frames = c.get_bool("store_frames") && s.frame_reward();
  s.compress_frames = c.get_bool("compress_frames");
  s.reward_scale = reward_scale_from(c.get_string("reward_normalize"));
  s.reward_infer_batch = c.get_int("reward_infer_batch");
  s.reward_infer_bf16 = c.get_string("reward_infer_precision") == "bf16";
  s.progress_goal = c.get_double("progress_goal");
  s.show_progress = c.get_bool("progress");
  s.sac.hidden = c.get_int("sac.hidden");
  s.sac.hidden_layers = c.get_int("sac.layers");
  s.sac.batch_size = c.get_int("sac.batch_size");
  s.sac.lr = c.get_double("sac.lr");
  s.sac.alpha_lr = c.get_double("sac.alpha_lr");
  s.sac.init_temperature = c.get_double("sac.init_temperature");
  s.sac.gradients = c.get_string("sac.gradients") == "autograd" ? rl::SacGradientsKind::Autograd : rl::SacGradientsKind::Derived;
  return s;
}

}  // namespace erlvlm::train
