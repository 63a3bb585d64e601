// Algorithm 1 of the paper (erlvlm/train/train.h has the schedule): the env steps, SAC's
// updates, and when the feedback sessions, fits and relabelling come. The parts live beside it:
// feedback.h (sessions, the rating dataset, the fit), step_rewards.h (the buffer's rewards),
// step_store.h (what is kept per step), evaluation.h, checkpoint_state.h, metrics_table.h.
#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <map>
#include <random>
#include <sstream>

#include "erlvlm/compute/threads.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/progress.h"
#include "erlvlm/core/system.h"
#include "erlvlm/env/env.h"
#include "erlvlm/reward/archive_file.h"
#include "erlvlm/reward/config.h"
#include "erlvlm/reward/dataset.h"
#include "erlvlm/reward/ensemble.h"
#include "erlvlm/rl/replay_buffer.h"
#include "erlvlm/rl/sac.h"
#include "erlvlm/teacher/teacher.h"
#include "erlvlm/train/run_dir.h"
#include "erlvlm/train/train.h"
#include "erlvlm/train/evaluation.h"
#include "feedback.h"
#include "erlvlm/train/metrics_table.h"
#include "settings.h"
#include "step_rewards.h"
#include "step_store.h"

namespace erlvlm::train {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

// Runs f and adds its wall time to `seconds`.
template <typename F>
void timed(double& seconds, F&& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// sessions.csv's rows after its first `kept` ones: asked step -> applied step.
std::map<int64_t, int64_t> landings_after(const fs::path& sessions, size_t kept) {
  std::map<int64_t, int64_t> out;
  const auto rows = numbers_in_columns(sessions.string(), {"step", "applied_step"});
  for (size_t i = kept; i < rows.size(); ++i)
    if (!std::isnan(rows[i][0]) && !std::isnan(rows[i][1]))
      out[static_cast<int64_t>(rows[i][0])] = static_cast<int64_t>(rows[i][1]);
  return out;
}

FrameKeeping frame_keeping(const LoopSettings& s) {
  if (!s.frame_reward()) return FrameKeeping::None;
  if (!s.store_frames) return FrameKeeping::Rerendered;
  return s.compress_frames ? FrameKeeping::Compressed : FrameKeeping::Raw;
}

// The episode in progress.
struct Episode {
  bool open = false;
  double learned_return = 0, true_return = 0;
  double progress_start = NAN;
  bool success = false;
};

// The sums behind one metrics.csv row: training episodes and SAC's updates (PEBBLE's included:
// their reward is the intrinsic one) since the last row. A policy that loses what it learned
// shows there first (its temperature, entropy, the critic's loss).
struct RowSums {
  int64_t episodes = 0, successes = 0;
  double learned_return = 0, true_return = 0;
  int64_t updates = 0;
  double critic_loss = 0, actor_loss = 0, entropy = 0, batch_reward = 0;
  void add(const rl::SacStats& s) {
    ++updates, critic_loss += s.critic_loss, actor_loss += s.actor_loss, entropy += s.entropy,
        batch_reward += s.batch_reward;
  }
  void add(const Episode& e) {
    ++episodes, successes += e.success, learned_return += e.learned_return, true_return += e.true_return;
  }
};

// One feedback round's costs (a sessions.csv row). step: when the session was asked;
// applied_step: when its fit and relabelling gave the buffer the new reward (the same step
// unless async_feedback). session_s: what the loop stood still for the answers; answer_s: from
// asking to the last answer.
struct SessionRow {
  int64_t step = 0, applied_step = 0, answers = 0, fit_passes = 0, relabelled = 0;
  double fit_s = 0, relabel_s = 0, session_s = 0, answer_s = 0, reward_acc = NAN;
};

class Loop {
 public:
  Loop(const Config& config, const TrainOptions& options, RunDir run);
  TrainResult run();
  // For evaluate_run: the checkpoint's state only.
  void load_for_eval();
  EvalResult evaluate(int episodes, const std::string& record_dir, bool show_progress, bool learned_return = true);
  void write_expert_curve(const fs::path& file);

 private:
  bool learned() const { return settings_.learned_reward(); }
  // Algorithm 1's parts, in the order a step meets them.
  void start_or_resume();
  void start_episode();
  void choose_action();
  void learn_before_step();  // the feedback round when due, then SAC's update
  // A session, a fit on the whole dataset, the relabelling of the buffer; a sessions.csv row.
  // `answers` gets the session's answers (the loop waits for them; it sets row.session_s).
  void feedback_round(const std::function<void(SessionRow&)>& answers);
  void feedback_round();  // a synchronous session, asked and answered now
  // async_feedback: asks the due session in the background; false when it ran synchronously
  // (nothing to ask, or async_feedback off).
  bool ask_in_background();
  bool answers_due() const;  // the session in flight is answered, or its deadline has come
  void land_session();       // the fit and relabelling of the session in flight
  bool first_session_in_flight() const;
  void reset_critic();       // PEBBLE's: a fresh critic, then reset_update SAC updates
  void take_step();          // acts, stores the step, rewards it
  void end_of_step();        // evaluation, checkpoint, progress line
  void give_reference_frame();
  float model_reward(const Image& frame);
  TrainResult result() const;
  double wall_seconds() const;

  std::vector<Column<EvalResult>> metrics_columns() const;
  static std::vector<Column<SessionRow>> session_columns();
  void write_metrics_row(const EvalResult& eval);
  std::vector<StateField> checkpoint_fields();
  void save_checkpoint();
  void load_checkpoint(const fs::path& dir);
  // The files a run starts with (config.yaml first: it marks the folder as a run). `replace`:
  // all of them; else only those missing (a run killed while starting them).
  void write_start_files(bool replace);
  void check_resume_config();

  Config config_;
  LoopSettings settings_;
  TrainOptions options_;
  RunDir run_;
  int64_t capacity_, state_dim_ = 0;
  std::unique_ptr<env::Env> env_, eval_env_;
  std::unique_ptr<rl::ReplayBuffer> buffer_;
  std::unique_ptr<rl::SacAgent> agent_;
  std::unique_ptr<reward::RewardEnsemble> ensemble_;
  std::unique_ptr<similarity::SimilarityModel> similarity_;  // clip-score and roboclip
  std::unique_ptr<StepStore> store_;
  std::unique_ptr<StepRewards> rewards_;
  std::unique_ptr<Feedback> feedback_;  // null for env-reward and none
  bool async_ = false;                  // async_feedback, with a teacher
  // A resumed async run lands each session asked after its checkpoint where the killed run did
  // (asked step -> applied step, from sessions.csv): it then asks the same queries again, and
  // the answer store answers them.
  std::map<int64_t, int64_t> replay_landings_;
  std::mt19937_64 action_rng_;

  // The step being taken.
  std::vector<float> obs_, next_obs_, act_;
  std::vector<double> act_d_;
  Episode episode_now_;
  std::unique_ptr<Progress> progress_;
  double last_success_ = NAN;

  // Counters (checkpointed).
  int64_t step_ = 0, episode_ = 0, metric_rows_ = 0, session_rows_ = 0, next_save_ = 0;
  int64_t reward_step_ = -1;  // the step the buffer's current learned reward took effect
  double wall_before_ = 0;
  // Wall seconds spent in each phase, whole run (the rest is env steps, renders, SAC updates).
  struct PhaseSeconds {
    double session = 0, fit = 0, relabel = 0, eval = 0;
  } phase_s_;
  RowSums row_;
  std::chrono::steady_clock::time_point start_;
  int64_t start_step_ = 0;
};

Loop::Loop(const Config& config, const TrainOptions& options, RunDir run)
    : config_(config), settings_(loop_settings_from(config)), options_(options), run_(std::move(run)) {
  capacity_ = config_.get_int("replay_capacity") > 0 ? config_.get_int("replay_capacity") : settings_.schedule.num_train_steps;
  if (options_.resume && run_.has_checkpoint() && fs::exists(run_.run_info())) {
    // A resumed run keeps its buffer's size (num_train_steps may have been extended).
    const json info = read_json_file(run_.run_info().string());
    if (!info.contains("replay_capacity") || !info["replay_capacity"].is_number_integer())
      throw Error(run_.run_info().string() + ": no replay_capacity");
    capacity_ = info["replay_capacity"].get<int64_t>();
  }
  // Every phase computes on OpenMP's threads: the CNN's convolutions on oneDNN, SAC's and the
  // k-NN's matrix products on oneDNN's sgemm (rl/dense.h); OpenBLAS keeps one thread.
  compute::set_compute_threads(reward::compute_threads_from(config_), -1);

  env_ = env::make_env(config_);
  eval_env_ = env::make_env(config_);
  env_->reset(training_episode_seed(settings_.seed, 0));
  state_dim_ = static_cast<int64_t>(env_->state().size());
  const int64_t obs_dim = static_cast<int64_t>(env_->observation_space().size());
  const int64_t act_dim = static_cast<int64_t>(env_->action_space().size());
  obs_.resize(obs_dim), next_obs_.resize(obs_dim), act_.resize(act_dim), act_d_.resize(act_dim);

  action_rng_.seed(derive_seed(settings_.seed, Stream::SeedActions));
  buffer_ = std::make_unique<rl::ReplayBuffer>(capacity_, obs_dim, act_dim);
  agent_ = std::make_unique<rl::SacAgent>(obs_dim, act_dim, settings_.sac, derive_seed(settings_.seed, Stream::Agent));
  if (learned()) {
    ensemble_ = std::make_unique<reward::RewardEnsemble>(reward::net_spec_from(config_),
                                                         derive_seed(settings_.seed, Stream::RewardInit));
    ensemble_->set_inference_bf16(settings_.reward_infer_bf16);
  }
  if (settings_.similarity_reward()) {
    const bool clip = settings_.method == Method::ClipScore;
    similarity_ = std::make_unique<similarity::SimilarityModel>(
        config_.get_string(clip ? "clip.model_dir" : "roboclip.model_dir"),
        clip ? similarity::ModelKind::Image : similarity::ModelKind::Video);
    if (!clip && !config_.get_string("roboclip.demo_video").empty())
      similarity_->use_demo_video(config_.get_string("roboclip.demo_video"));
  }
  store_ = std::make_unique<StepStore>(capacity_, state_dim_, settings_.image_size, frame_keeping(settings_),
                                       settings_.frame_reward() ? env::make_env(config_) : nullptr);
  rewards_ = std::make_unique<StepRewards>(settings_, capacity_, ensemble_.get(), similarity_.get());
  if (learned()) feedback_ = std::make_unique<Feedback>(config_, settings_, run_, *store_, *ensemble_);
  async_ = feedback_ && settings_.async_feedback;
}

// ---- Algorithm 1 ---------------------------------------------------------------------------

TrainResult Loop::run() {
  start_or_resume();
  const int64_t total = settings_.schedule.num_train_steps;
  start_ = std::chrono::steady_clock::now();
  start_step_ = step_;
  progress_ = std::make_unique<Progress>("train", total, options_.show_progress && settings_.show_progress, step_);
  last_success_ = last_number_in_column(run_.metrics().string(), "eval_success");  // a finished run evaluates nothing
  bool stopping = false;
  while (step_ < total) {
    if (options_.stop_after_step > 0 && step_ >= options_.stop_after_step) {
      progress_->finish("stopped");
      TrainResult r;
      r.steps = step_;
      return r;
    }
    stopping = stopping || (options_.should_stop && options_.should_stop());
    if (!episode_now_.open) {
      if (stopping) break;
      start_episode();
    }
    choose_action();
    learn_before_step();
    take_step();
    end_of_step();
  }
  if (settings_.frame_reward()) episode_now_.learned_return += rewards_->reward_pending(*buffer_);
  if (stopping && step_ < total) {
    if (async_ && feedback_->session_in_flight()) land_session();
    save_checkpoint();
    progress_->finish("stopped");
    TrainResult r = result();
    r.stopped = true;
    return r;
  }
  if (episode_now_.open) save_checkpoint();  // a run whose length is not a whole number of episodes
  progress_->finish();
  write_expert_curve(run_.expert_reward());
  return result();
}

void Loop::start_episode() {
  const auto& o = env_->reset(training_episode_seed(settings_.seed, episode_));
  std::copy(o.begin(), o.end(), obs_.begin());
  episode_now_ = Episode{};
  episode_now_.open = true;
}

void Loop::choose_action() {
  if (step_ < settings_.schedule.num_seed_steps) {
    std::uniform_real_distribution<float> uniform(-1.0f, 1.0f);
    for (auto& a : act_) a = uniform(action_rng_);
  } else {
    agent_->act(obs_.data(), act_.data(), true);
  }
}

void Loop::learn_before_step() {
  const Schedule& k = settings_.schedule;
  const int64_t first = k.first_feedback_step();
  if (async_ && feedback_->session_in_flight() && answers_due()) land_session();
  const bool feedback_now = k.is_feedback_step(step_, learned(), feedback_ ? feedback_->queries_spent() : 0);
  // A fit changes the reward model: the steps before it get their rewards from the model they
  // were taken under. Before an episode ends, a short run may hold no rewarded step for SAC yet.
  if (settings_.frame_reward() && (feedback_now || (step_ > k.num_seed_steps && buffer_->pending() == buffer_->size())))
    episode_now_.learned_return += rewards_->reward_pending(*buffer_);
  if (step_ == first) {
    if (!ask_in_background()) {
      feedback_round();
      reset_critic();
    }
  } else if (step_ > first) {
    if (feedback_now && !ask_in_background()) {
      feedback_round();
      // Not in the paper: a critic fitted to the previous reward model's labels can keep
      // values the relabelled buffer no longer supports (docs/TRAIN.md, sweep-into-quick).
      if (k.reset_critic_each_session) reset_critic();
    }
    // Until the first answers are in, PEBBLE's unsupervised phase goes on.
    if (first_session_in_flight())
      row_.add(agent_->update_state_entropy(*buffer_, step_, k.knn_k));
    else
      row_.add(agent_->update(*buffer_, step_));
  } else if (step_ > k.num_seed_steps) {
    row_.add(agent_->update_state_entropy(*buffer_, step_, k.knn_k));
  }
}

void Loop::feedback_round() {
  feedback_round([&](SessionRow& row) {
    timed(row.session_s, [&] { feedback_->run_session(step_, buffer_->size(), episode_); });
    row.answer_s = row.session_s;
  });
}

bool Loop::ask_in_background() {
  return async_ && feedback_->start_session(step_, buffer_->size(), episode_);
}

bool Loop::first_session_in_flight() const {
  return async_ && feedback_->session_asked_step() == settings_.schedule.first_feedback_step();
}

bool Loop::answers_due() const {
  const int64_t asked = feedback_->session_asked_step();
  if (const auto r = replay_landings_.find(asked); r != replay_landings_.end()) return step_ >= r->second;
  if (feedback_->session_answered()) return true;
  const int64_t lag = settings_.async_feedback_deadline, interval = settings_.schedule.num_interact;
  return step_ >= asked + (lag > 0 ? std::min(lag, interval) : interval);
}

void Loop::land_session() {
  const int64_t asked = feedback_->session_asked_step();
  const bool first = asked == settings_.schedule.first_feedback_step();
  // The steps taken under the reward model the fit replaces get their rewards from it first.
  if (settings_.frame_reward()) episode_now_.learned_return += rewards_->reward_pending(*buffer_);
  feedback_round([&](SessionRow& row) {
    row.step = asked;
    timed(row.session_s, [&] { row.answer_s = feedback_->finish_session(); });
  });
  if (first || settings_.schedule.reset_critic_each_session) reset_critic();
}

void Loop::feedback_round(const std::function<void(SessionRow&)>& answers) {
  SessionRow row;
  row.step = row.applied_step = step_;
  if (learned()) {
    answers(row);
    timed(row.fit_s, [&] { row.fit_passes = feedback_->fit(); });
    reward_step_ = step_;
  }
  timed(row.relabel_s, [&] {
    const bool rated_scale = learned() && settings_.reward_scale == RewardScale::Rated;
    rewards_->relabel(*buffer_, *store_, rated_scale ? feedback_->rated_reward_span() : std::nullopt);
  });
  phase_s_.session += row.session_s, phase_s_.fit += row.fit_s, phase_s_.relabel += row.relabel_s;
  if (!learned()) return;
  row.answers = feedback_->answers();
  row.relabelled = buffer_->size();
  row.reward_acc = feedback_->reward_accuracy();
  append_text(run_.sessions(), csv_row(session_columns(), row));
  ++session_rows_;
}

void Loop::reset_critic() {
  agent_->reset_critic();
  // Numbered from 0 as in PEBBLE's update_after_reset: the target network follows every
  // critic_target_update_frequency-th of them.
  for (int64_t i = 0; i < settings_.schedule.reset_update; ++i) row_.add(agent_->update(*buffer_, i));
}

void Loop::take_step() {
  std::copy(act_.begin(), act_.end(), act_d_.begin());
  const auto& sr = env_->step(act_d_);
  const bool done = sr.truncated || sr.terminated;
  std::copy(sr.observation.begin(), sr.observation.end(), next_obs_.begin());
  const int64_t slot = buffer_->next_slot();
  if (std::isnan(episode_now_.progress_start)) episode_now_.progress_start = sr.info.progress;
  StepInfo info;
  info.episode = episode_;
  info.episode_step = env_->elapsed_steps() - 1;
  info.progress = env::episode_progress(sr.info.progress, episode_now_.progress_start, settings_.progress_goal);
  info.success = sr.info.success;
  info.true_reward = sr.reward;
  if (settings_.frame_reward()) {
    uint8_t* frame = rewards_->next_pending_frame(*buffer_);
    image_to_chw(env_->render(), settings_.image_size, frame);
    const std::vector<double> sim_state = env_->state();
    store_->put(slot, info, &sim_state, frame);
    if (ensemble_ && !ensemble_->has_reference_frame()) give_reference_frame();
    buffer_->add_pending(obs_.data(), act_.data(), next_obs_.data(), done, sr.terminated);
    if (done || rewards_->batch_full(*buffer_)) episode_now_.learned_return += rewards_->reward_pending(*buffer_);
  } else {
    store_->put(slot, info, nullptr, nullptr);
    float reward = settings_.task_reward() ? static_cast<float>(sr.reward) : 0.0f;
    if (settings_.episode_reward()) {
      image_to_chw(env_->render(), settings_.image_size, rewards_->next_episode_frame());
      if (done) reward = rewards_->end_episode();  // RoboCLIP's: the last step's, 0 before it
    }
    buffer_->add(obs_.data(), act_.data(), reward, next_obs_.data(), done, sr.terminated);
    episode_now_.learned_return += reward;
  }
  episode_now_.true_return += sr.reward;
  episode_now_.success = episode_now_.success || sr.info.success;
  obs_.swap(next_obs_);
  ++step_;
  if (done) {
    episode_now_.open = false;
    ++episode_;
    row_.add(episode_now_);
  }
}

void Loop::end_of_step() {
  const int64_t total = settings_.schedule.num_train_steps;
  if (async_ && step_ == total && feedback_->session_in_flight()) land_session();  // what was paid for is kept
  if (step_ % settings_.eval_frequency == 0 || step_ == total) {
    EvalResult ev;
    timed(phase_s_.eval, [&] {
      ev = evaluate(static_cast<int>(settings_.num_eval_episodes), "", false, settings_.eval_learned_return);
    });
    last_success_ = ev.success_rate;
    write_metrics_row(ev);
  }
  // Checkpoints only at episode ends: the env needs no saving (the next episode's reset seed
  // follows from the episode counter). None while a session is in flight: the first episode end
  // after it lands takes the checkpoint.
  const bool in_flight = async_ && feedback_->session_in_flight();
  if (!episode_now_.open && !in_flight && (step_ >= next_save_ || step_ == total)) {
    while (next_save_ <= step_) next_save_ += settings_.save_interval;
    save_checkpoint();
  }
  if (step_ % 100 == 0 || step_ == total) {
    const int64_t spent = feedback_ ? feedback_->queries_spent() : 0, answers = feedback_ ? feedback_->answers() : 0;
    char status[160];
    std::snprintf(status, sizeof status, "success %s  queries %lld/%lld  ratings %lld",
                  std::isnan(last_success_) ? "-" : std::to_string(last_success_).substr(0, 4).c_str(),
                  static_cast<long long>(spent), static_cast<long long>(settings_.schedule.max_feedback),
                  static_cast<long long>(answers));
    progress_->update(step_, status + (feedback_ ? feedback_->class_counts_text() : std::string()));
  }
}

// ---- Start, resume, checkpoints ------------------------------------------------------------

void Loop::start_or_resume() {
  if (options_.resume && run_.has_checkpoint()) {
    check_resume_config();
    load_checkpoint(run_.latest_checkpoint());
    // Rows and answers written after the checkpoint are produced again (the same, from the
    // restored streams and the answer store); keep the files consistent with the checkpoint.
    truncate_lines(run_.metrics(), metric_rows_ + 1, {});
    upgrade_csv_header(run_.metrics(), csv_header(metrics_columns()));
    if (learned()) {
      truncate_lines(feedback_->answers_file(), feedback_->answers(), run_.after_checkpoint());
      if (async_) replay_landings_ = landings_after(run_.sessions(), static_cast<size_t>(session_rows_));
      truncate_lines(run_.sessions(), session_rows_ + 1, {});
      upgrade_csv_header(run_.sessions(), csv_header(session_columns()));
      feedback_->restore_budget_used();
    }
    // The config may differ in a key a resume may change (e.g. num_train_steps): record the new one.
    write_start_files(false);
  } else {
    // A new run, or one stopped before its first checkpoint: nothing of it counts yet, so it
    // starts again with the config given (a resume may correct a value that never ran).
    if (options_.resume) {
      if (learned()) truncate_lines(feedback_->answers_file(), 0, run_.after_checkpoint());
      if (async_ && fs::exists(run_.sessions())) replay_landings_ = landings_after(run_.sessions(), 0);
      run_.remove_partial_checkpoint();
    }
    write_start_files(true);
  }
  if (next_save_ == 0) next_save_ = settings_.save_interval;
}

std::vector<StateField> Loop::checkpoint_fields() {
  std::vector<StateField> fields = {
      plain_field("step", step_),
      plain_field("episode", episode_),
      plain_field("metric_rows", metric_rows_),
      plain_field("session_rows", session_rows_, kOptionalField),  // older checkpoints: no sessions.csv
      plain_field("next_save", next_save_),
      plain_field("reward_step", reward_step_, kOptionalField),
      array_field("phase_s", kOptionalField, phase_s_.session, phase_s_.fit, phase_s_.relabel, phase_s_.eval),
      {"wall_s", [this] { return json(wall_seconds()); }, [this](const json& j) { wall_before_ = j.get<double>(); }},
      array_field("row", true, row_.episodes, row_.successes, row_.learned_return, row_.true_return),
      // Checkpoints from before the SAC columns have none: that row's means start at the resume.
      array_field("sac_row", kOptionalField, row_.updates, row_.critic_loss, row_.actor_loss, row_.entropy,
                  row_.batch_reward),
      rng_field("action_rng", action_rng_),
      rng_field("agent_rng", agent_->rng()),
  };
  auto add = [&](std::vector<StateField> more) { fields.insert(fields.end(), more.begin(), more.end()); };
  add(rewards_->checkpoint_fields());
  if (feedback_) add(feedback_->checkpoint_fields());
  return fields;
}

void Loop::save_checkpoint() {
  run_.save_checkpoint([&](const fs::path& dir) {
    torch::serialize::OutputArchive a;
    {
      torch::serialize::OutputArchive agent, buffer, store;
      agent_->save(agent);
      buffer_->save(buffer);
      store_->save(store);
      a.write("agent", agent);
      a.write("buffer", buffer);
      a.write("store", store);
    }
    if (feedback_) feedback_->save(a, dir);
    a.write("torch_rng", at::detail::getDefaultCPUGenerator().get_state());
    reward::save_archive_file(a, (dir / "state.pt").string());
    write_file_atomic((dir / "state.json").string(), save_state(checkpoint_fields()).dump(1) + "\n");
  });
}

void Loop::load_checkpoint(const fs::path& dir) {
  const fs::path state_file = dir / "state.json";
  const json state = read_json_file(state_file.string(), kMaxRatingsFileBytes);
  torch::serialize::InputArchive a;
  reward::load_archive_file(a, (dir / "state.pt").string());
  {
    torch::serialize::InputArchive agent, buffer, store;
    a.read("agent", agent);
    a.read("buffer", buffer);
    a.read("store", store);
    agent_->load(agent);
    buffer_->load(buffer);
    store_->load(store, buffer_->size());
  }
  load_state(checkpoint_fields(), state, state_file.string());
  if (feedback_) {
    feedback_->load(a, dir);
    give_reference_frame();  // the loaded ensemble has none
  }
  torch::Tensor g;
  a.read("torch_rng", g);
  at::Generator gen = at::detail::getDefaultCPUGenerator();  // a handle on the global generator
  gen.set_state(g);
}

void Loop::load_for_eval() {
  if (!run_.has_checkpoint()) throw Error(run_.root().string() + " has no checkpoint (checkpoints/latest) yet");
  load_checkpoint(run_.latest_checkpoint());
}

void Loop::give_reference_frame() {
  // The camera is fixed: the reward CNN computes only what differs from this frame (the same
  // rewards, bit for bit).
  const auto& first = store_->first_frame();
  if (first.empty() || !ensemble_) return;
  const int64_t S = settings_.image_size;
  ensemble_->set_reference_frame(torch::from_blob(const_cast<uint8_t*>(first.data()), {3, S, S}, torch::kUInt8));
}

void Loop::write_start_files(bool replace) {
  const auto missing = [&](const fs::path& p) { return replace || !fs::exists(p); };
  config_.save(run_.config().string());
  fs::create_directories(run_.images());
  if (missing(run_.root() / "dataset.yaml")) {
    reward::DatasetInfo info;
    info.num_ratings = settings_.num_ratings;
    info.rating_labels = teacher::resolve_labels(config_);
    info.task_description = config_.get_string("task_description");
    reward::write_dataset_info(run_.root().string(), info);
  }
  if (missing(run_.metrics())) write_file_atomic(run_.metrics().string(), csv_header(metrics_columns()));
  if (learned() && missing(run_.sessions())) write_file_atomic(run_.sessions().string(), csv_header(session_columns()));
  if (missing(run_.ratings())) write_file_atomic(run_.ratings().string(), "");
  if (settings_.preferences() && missing(run_.preferences())) write_file_atomic(run_.preferences().string(), "");
  if (!missing(run_.run_info())) return;
  const FrameKeeping keeping = store_->keeping();
  const bool frames_kept = keeping == FrameKeeping::Raw || keeping == FrameKeeping::Compressed;
  const int64_t frame_bytes = frames_kept ? store_->frame_bytes() : 0;
  json run{{"task", config_.get_string("task")},
           {"init", config_.get_string("init")},
           {"camera", config_.get_string("camera").empty() ? config_.get_string("task") + "-v2" : config_.get_string("camera")},
           {"method", config_.get_string("method")},
           {"group", config_.get_string("report_group")},
           // The paper's images are of MetaWorld's meshes (assets=metaworld:DIR); the builtin
           // scenes are the project's own approximation of them.
           {"scene", config_.get_string("assets") == "builtin" ? "builtin (not the paper's scene)" : config_.get_string("assets")},
           {"seed", settings_.seed},
           {"task_description", config_.get_string("task_description")},
           {"rating_labels", teacher::resolve_labels(config_)},
           {"image_size", settings_.image_size},
           {"state_dim", state_dim_},
           {"replay_capacity", capacity_},
           {"bytes_per_step",
            {{"replay", buffer_->bytes() / capacity_},
             {"frame", frame_bytes},
             {"frame_kept_as", !frames_kept ? "re-rendered from sim_state"
                               : keeping == FrameKeeping::Compressed ? "zstd against the first frame"
                                                                     : "raw"},
             {"sim_state", state_dim_ * 8},
             {"step_info", 8 + 8 + 8 + 1 + 8}}}};
  write_file_atomic((run_.run_info()).string(), run.dump(2) + "\n");
}

void Loop::check_resume_config() {
  train::check_resume_config(load_run_config(run_.root().string()), config_, resume_may_change, run_.root(),
                             "only schedule length, query budget, evaluation, threads, the reward inference's "
                             "precision and teacher connection settings may change");
}

// ---- Evaluation and metrics ----------------------------------------------------------------

float Loop::model_reward(const Image& frame) {
  std::vector<uint8_t> chw(store_->frame_bytes());
  image_to_chw(frame, settings_.image_size, chw.data());
  return rewards_->model_reward(chw.data());
}

EvalResult Loop::evaluate(int episodes, const std::string& record_dir, bool show_progress, bool learned_return) {
  FrameReward reward;
  if (learned_return && settings_.frame_reward()) reward = [this](const Image& f) { return model_reward(f); };
  const Policy policy = [this](const float* obs, float* action) { agent_->act(obs, action, false); };
  EvalResult r = evaluate_policy(*eval_env_, policy, settings_.seed, episodes, reward, record_dir, show_progress);
  r.checkpoint_step = step_;
  return r;
}

void Loop::write_expert_curve(const fs::path& file) {
  FrameReward reward;
  if (settings_.frame_reward()) reward = [this](const Image& f) { return model_reward(f); };
  train::write_expert_curve(*eval_env_, settings_.seed, settings_.progress_goal, reward, file);
}

double Loop::wall_seconds() const {
  return wall_before_ + std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

TrainResult Loop::result() const {
  TrainResult r;
  r.steps = step_;
  r.final_success = last_success_;
  r.queries_spent = feedback_ ? feedback_->queries_spent() : 0;
  r.ratings = feedback_ ? feedback_->answers() : 0;
  r.wall_s = wall_seconds();
  return r;
}

std::vector<Column<EvalResult>> Loop::metrics_columns() const {
  const auto num = csv_number;
  const auto count = [](int64_t v) { return std::to_string(v); };
  const auto seconds_here = [this] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(); };
  const auto per_episode = [this](double sum) { return row_.episodes ? sum / static_cast<double>(row_.episodes) : NAN; };
  const auto per_update = [this](double sum) { return row_.updates ? sum / static_cast<double>(row_.updates) : NAN; };
  const Feedback* f = feedback_.get();
  using Eval = const EvalResult&;
  std::vector<Column<EvalResult>> c = {
      {"step", [=](Eval) { return count(step_); }},
      {"episodes", [=](Eval) { return count(episode_); }},
      {"train_return_learned",
       [=](Eval) { return num(learned() || settings_.similarity_reward() ? per_episode(row_.learned_return) : NAN); }},
      {"train_return_true", [=](Eval) { return num(per_episode(row_.true_return)); }},
      {"train_success", [=](Eval) { return num(per_episode(static_cast<double>(row_.successes))); }},
      {"eval_success", [=](Eval e) { return num(e.success_rate); }},
      {"eval_return_true", [=](Eval e) { return num(e.mean_true_return); }},
      {"eval_return_learned", [=](Eval e) { return num(settings_.frame_reward() ? e.mean_learned_return : NAN); }},
      {"ratings", [=](Eval) { return count(f ? f->answers() : 0); }},
  };
  // env-reward and none runs keep the rating scale's columns (zero counts), so every run's table reads alike.
  std::vector<std::string> classes = f ? f->class_names() : std::vector<std::string>{};
  for (int64_t k = 0; !f && k < settings_.num_ratings; ++k) classes.push_back("rated_" + std::to_string(k));
  for (size_t k = 0; k < classes.size(); ++k)
    c.push_back({classes[k], [=](Eval) { return count(f ? f->class_counts()[k] : 0); }});
  const std::vector<Column<EvalResult>> rest = {
      {"reward_acc", [=](Eval) { return num(f ? f->reward_accuracy() : NAN); }},
      {"fit_passes", [=](Eval) { return count(f ? f->fit_passes() : 0); }},
      {"teacher_acc", [=](Eval) { return num(f ? f->teacher_accuracy() : NAN); }},
      {"queries_spent", [=](Eval) { return count(f ? f->queries_spent() : 0); }},
      {"queries_failed", [=](Eval) { return count(f ? f->queries_failed() : 0); }},
      {"sessions", [=](Eval) { return count(f ? f->sessions() : 0); }},
      {"wall_s", [=](Eval) { return num(wall_before_ + seconds_here()); }},
      {"steps_per_s", [=](Eval) { const double s = seconds_here(); return num(s > 0 ? (step_ - start_step_) / s : NAN); }},
      {"session_s", [=](Eval) { return num(phase_s_.session); }},
      {"fit_s", [=](Eval) { return num(phase_s_.fit); }},
      {"relabel_s", [=](Eval) { return num(phase_s_.relabel); }},
      {"eval_s", [=](Eval) { return num(phase_s_.eval); }},
      {"sac_updates", [=](Eval) { return count(row_.updates); }},
      {"critic_loss", [=](Eval) { return num(per_update(row_.critic_loss)); }},
      {"actor_loss", [=](Eval) { return num(per_update(row_.actor_loss)); }},
      {"actor_entropy", [=](Eval) { return num(per_update(row_.entropy)); }},
      {"alpha", [=](Eval) { return num(agent_->alpha()); }},
      {"batch_reward", [=](Eval) { return num(per_update(row_.batch_reward)); }},
      {"reward_step", [=](Eval) { return reward_step_ < 0 ? std::string() : count(reward_step_); }},
  };
  c.insert(c.end(), rest.begin(), rest.end());
  return c;
}

std::vector<Column<SessionRow>> Loop::session_columns() {
  const auto count = [](int64_t v) { return std::to_string(v); };
  using Row = const SessionRow&;
  return {
      {"step", [=](Row r) { return count(r.step); }},
      {"ratings", [=](Row r) { return count(r.answers); }},
      {"fit_passes", [=](Row r) { return count(r.fit_passes); }},
      {"fit_s", [](Row r) { return csv_number(r.fit_s); }},
      {"relabel_frames", [=](Row r) { return count(r.relabelled); }},
      {"relabel_s", [](Row r) { return csv_number(r.relabel_s); }},
      {"session_s", [](Row r) { return csv_number(r.session_s); }},
      {"reward_acc", [](Row r) { return csv_number(r.reward_acc); }},
      {"applied_step", [=](Row r) { return count(r.applied_step); }},
      {"answer_s", [](Row r) { return csv_number(r.answer_s); }},
  };
}

void Loop::write_metrics_row(const EvalResult& ev) {
  append_text(run_.metrics(), csv_row(metrics_columns(), ev));
  ++metric_rows_;
  row_ = {};
}

}  // namespace

Config load_run_config(const std::string& run_dir) {
  fs::path p = fs::path(run_dir) / "config.yaml";
  if (!fs::exists(p)) throw Error(run_dir + " holds no run (no config.yaml)");
  return resolve_train_config({p.string()}, {});
}

TrainResult run_training(const Config& config, const TrainOptions& options) {
  if (options.run_dir.empty()) throw Error("no run directory given");
  // Taken and locked before anything is built (a VLM teacher creates its answer store in it); a
  // new run's folder that building the loop left without a file is removed again.
  RunDir run = options.resume ? RunDir::resume(options.run_dir) : RunDir::create(options.run_dir);
  Loop loop(config, options, std::move(run));
  return loop.run();
}

EvalResult evaluate_run(const std::string& run_dir, const EvalOptions& options) {
  Config c = load_run_config(run_dir);
  // A run made with bf16 inference on another CPU evaluates here in fp32 where this one lacks
  // AVX512-BF16: only the learned return depends on it.
  const std::string made_with = c.get_string("reward_infer_precision");
  if (made_with == "bf16" && !cpu_has_native_bf16()) c.set("reward_infer_precision", "fp32", "erlvlm eval");
  TrainOptions o;
  o.run_dir = run_dir;
  o.resume = true;  // the run's own buffer size
  Loop loop(c, o, RunDir::unlocked(run_dir));
  loop.load_for_eval();
  auto r = loop.evaluate(options.episodes, options.record_dir, options.show_progress);
  r.reward_precision = c.get_string("reward_infer_precision");
  r.run_reward_precision = made_with;
  loop.write_expert_curve(RunDir::unlocked(run_dir).expert_reward());
  return r;
}

}  // namespace erlvlm::train
