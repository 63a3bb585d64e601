// Offline training: a fixed dataset of transitions, one IQL (or BC) update a step, evaluation in
// the simulator every eval_frequency steps, checkpoints for resume.
#include "erlvlm/offline/offline_train.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>

#include "erlvlm/compute/threads.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/progress.h"
#include "erlvlm/core/system.h"
#include "erlvlm/env/env.h"
#include "erlvlm/offline/collect.h"
#include "erlvlm/reward/archive_file.h"
#include "erlvlm/rl/iql.h"
#include "erlvlm/rl/replay_buffer.h"
#include "erlvlm/train/checkpoint_state.h"
#include "erlvlm/train/evaluation.h"
#include "erlvlm/train/metrics_table.h"
#include "erlvlm/train/run_dir.h"

namespace erlvlm::offline {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

constexpr int64_t kMaxThreads = 256;

Algo algo_from(const Config& c) { return c.get_string("algo") == "bc" ? Algo::Bc : Algo::Iql; }

RewardSource reward_from(const Config& c) {
  const std::string& r = c.get_string("reward");
  return r == "sparse" ? RewardSource::Sparse : r == "env" ? RewardSource::Env : RewardSource::Learned;
}

// The name report groups runs by: the algorithm, and for IQL the reward it learned from.
std::string method_name(const Config& c) {
  return algo_from(c) == Algo::Bc ? "bc" : "iql-" + c.get_string("reward");
}

rl::IqlSettings iql_settings_from(const Config& c) {
  rl::IqlSettings s;
  s.hidden = c.get_int("iql.hidden");
  s.hidden_layers = c.get_int("iql.layers");
  s.lr = c.get_double("iql.lr");
  s.discount = c.get_double("iql.discount");
  s.expectile = c.get_double("iql.expectile");
  s.beta = c.get_double("iql.beta");
  s.max_weight = c.get_double("iql.max_weight");
  s.target_tau = c.get_double("iql.target_tau");
  s.batch_size = c.get_int("iql.batch_size");
  s.discrete_gripper = c.get_bool("iql.discrete_gripper");
  return s;
}

bool may_change_on_resume(const std::string& key) {
  return key == "num_train_steps" || key == "eval_frequency" || key == "num_eval_episodes" || key == "save_interval" ||
         key == "threads" || key == "show_progress";
}

// The means behind one metrics.csv row: the updates since the last row.
struct UpdateSums {
  int64_t updates = 0;
  double value_loss = 0, critic_loss = 0, actor_loss = 0, advantage = 0, weight = 0;
  void add(const rl::IqlStats& s) {
    ++updates, value_loss += s.value_loss, critic_loss += s.critic_loss, actor_loss += s.actor_loss,
        advantage += s.mean_advantage, weight += s.mean_weight;
  }
  double mean(double sum) const { return updates ? sum / static_cast<double>(updates) : NAN; }
};

class OfflineRun {
 public:
  OfflineRun(const Config& config, const train::TrainOptions& options, train::RunDir run);
  train::TrainResult run();

 private:
  void load_transitions(const data::Dataset& dataset);
  void make_eval_env(const data::Dataset& dataset);
  train::EvalResult evaluate();
  std::vector<train::Column<train::EvalResult>> metrics_columns() const;
  std::vector<train::StateField> checkpoint_fields();
  void save_checkpoint();
  void load_checkpoint();
  void write_start_files();
  double wall_seconds() const {
    return wall_before_ + std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }

  Config config_;
  train::TrainOptions options_;
  train::RunDir run_;
  Algo algo_;
  std::unique_ptr<rl::ReplayBuffer> transitions_;
  std::unique_ptr<rl::IqlAgent> agent_;
  std::unique_ptr<env::Env> eval_env_;  // null when the dataset names no task of this project
  json data_info_;                      // what run.json says of the dataset; a resume must match it
  int64_t step_ = 0, metric_rows_ = 0, next_save_ = 0;
  double wall_before_ = 0, last_success_ = NAN;
  UpdateSums sums_;
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
  int64_t start_step_ = 0;
};

OfflineRun::OfflineRun(const Config& config, const train::TrainOptions& options, train::RunDir run)
    : config_(config), options_(options), run_(std::move(run)), algo_(algo_from(config)) {
  compute::set_compute_threads(compute::resolve_compute_threads(config_.get_int("threads"), kMaxThreads), -1);
  const std::string path = config_.get_string("data");
  data::ReadOptions read;
  read.obs_keys = {config_.get_string("state_key")};
  read.sim_states = false;
  const data::Dataset dataset = data::read_hdf5(path, read);
  load_transitions(dataset);
  make_eval_env(dataset);
}

void OfflineRun::load_transitions(const data::Dataset& dataset) {
  const std::string path = config_.get_string("data"), key = config_.get_string("state_key");
  // Behaviour cloning reads no reward.
  const std::vector<float> rewards = algo_ == Algo::Bc ? std::vector<float>(static_cast<size_t>(dataset.total_steps()), 0.0f)
                                                       : step_rewards(dataset, reward_from(config_), path);
  std::vector<float> scaled = rewards;
  // The rating objective sees only min-max normalised returns, so nothing fixes the learned
  // reward's scale: rescaled to the sparse reward's [0, 1] over the dataset, a fixed map.
  if (reward_from(config_) == RewardSource::Learned && algo_ == Algo::Iql && config_.get_bool("reward_normalize") &&
      !scaled.empty()) {
    const auto [lo, hi] = std::minmax_element(scaled.begin(), scaled.end());
    const float low = *lo, span = *hi - *lo;
    for (float& r : scaled) r = span > 0 ? (r - low) / span : 0.0f;
  }
  const float scale = static_cast<float>(config_.get_double("reward_scale"));
  int64_t obs_dim = -1, act_dim = -1;
  for (const auto& d : dataset.demos) {
    const auto it = d.state_obs.find(key);
    if (it == d.state_obs.end()) throw Error(path + ": /data/" + d.name + "/obs/" + key + ": missing (state_key=" + key + ")");
    if (obs_dim < 0) obs_dim = it->second.dim, act_dim = d.action_dim;
    if (it->second.dim != obs_dim || d.action_dim != act_dim)
      throw Error(path + ": /data/" + d.name + ": its obs/" + key + " or actions differ in width from the first demo's");
  }
  transitions_ = std::make_unique<rl::ReplayBuffer>(dataset.total_steps(), obs_dim, act_dim);
  json::array_t per_demo_returns;
  size_t r = 0;
  double reward_sum = 0;
  for (const auto& d : dataset.demos) {
    const float* obs = d.state_obs.at(key).values.data();
    const int64_t T = d.steps();
    for (int64_t t = 0; t < T; ++t, ++r) {
      // The last step has no next observation: it ends the demo (no bootstrap through it).
      const bool last = t == T - 1;
      const float* next = obs + (last ? t : t + 1) * obs_dim;
      const float reward = scaled[r] * scale;
      reward_sum += reward;
      transitions_->add(obs + t * obs_dim, d.actions.data() + t * act_dim, reward, next, last, last);
    }
  }
  rl::IqlSettings iql = iql_settings_from(config_);
  if (iql.discrete_gripper) {
    if (act_dim < 2) throw Error(path + ": iql.discrete_gripper needs >= 2 action dimensions, the actions have " +
                                 std::to_string(act_dim));
    // Counted over the whole dataset, as the paper weighs its gripper labels.
    iql.gripper_class_weights = rl::inverse_frequency_weights(
        rl::gripper_labels(transitions_->all_actions().slice(0, 0, transitions_->size())), 2);
  }
  agent_ = std::make_unique<rl::IqlAgent>(obs_dim, act_dim, iql, static_cast<uint64_t>(config_.get_int("seed")));
  data_info_ = {{"path", path},
                {"demos", dataset.demos.size()},
                {"steps", dataset.total_steps()},
                {"reward_sum", reward_sum},
                {"obs_dim", obs_dim},
                {"action_dim", act_dim}};
  if (iql.discrete_gripper) data_info_["gripper_class_weights"] = iql.gripper_class_weights;
}

void OfflineRun::make_eval_env(const data::Dataset& dataset) {
  const json& args = dataset.env_args;
  std::string task = task_of_env_args(args);
  if (config_.is_set("task")) {
    const std::string asked = env::canonical_task_name(config_.get_string("task"));
    if (!task.empty() && asked != task)
      throw Error(config_.get_string("data") + ": its demonstrations are of " + task + " (env_args), the config says task=" + asked);
    task = asked;
  }
  if (task.empty()) return;  // no simulator to evaluate in: metrics.csv's eval columns stay empty
  if (!config_.is_set("task")) config_.set("task", json(task).dump(), "the dataset's env_args");
  // The evaluation environment is the one the data came from, unless a key is set here.
  if (args.contains("env_kwargs") && args["env_kwargs"].is_object())
    for (const auto& [key, value] : args["env_kwargs"].items())
      if (env::env_config_schema().find(key) && !config_.is_set(key))
        config_.set(key, value.dump(), "the dataset's env_args.env_kwargs");
  eval_env_ = env::make_env(config_);
  if (static_cast<int64_t>(eval_env_->observation_space().size()) != data_info_["obs_dim"].get<int64_t>() ||
      static_cast<int64_t>(eval_env_->action_space().size()) != data_info_["action_dim"].get<int64_t>())
    throw Error(config_.get_string("data") + ": obs/" + config_.get_string("state_key") + " and actions do not fit " + task +
                "'s observations and actions: evaluation in the simulator needs the env's own observation vector");
}

train::TrainResult OfflineRun::run() {
  if (options_.resume && run_.has_checkpoint()) {
    const json saved = read_json_file(run_.run_info().string());
    if (saved.value("data", json()) != data_info_)
      throw Error("cannot resume " + run_.root().string() + ": its dataset was " + saved.value("data", json()).dump() +
                  ", now it is " + data_info_.dump() + " (another file, or rewards relabelled since)");
    load_checkpoint();
    train::truncate_lines(run_.metrics(), metric_rows_ + 1, {});
    config_.save(run_.config().string());  // a longer schedule is recorded
  } else {
    if (options_.resume) run_.remove_partial_checkpoint();
    write_start_files();
  }
  const int64_t total = config_.get_int("num_train_steps"), every = config_.get_int("eval_frequency");
  const int64_t save_every = config_.get_int("save_interval");
  if (next_save_ == 0) next_save_ = save_every;
  start_ = std::chrono::steady_clock::now();
  start_step_ = step_;
  Progress progress("offline " + method_name(config_), total, options_.show_progress && config_.get_bool("show_progress"),
                    step_);
  last_success_ = train::last_number_in_column(run_.metrics().string(), "eval_success");
  const int64_t batch_size = agent_->settings().batch_size;
  bool stopped = false;
  while (step_ < total) {
    if (options_.stop_after_step > 0 && step_ >= options_.stop_after_step) {
      progress.finish("stopped");
      train::TrainResult r;
      r.steps = step_;
      return r;
    }
    if (options_.should_stop && options_.should_stop()) {
      stopped = true;
      break;
    }
    const rl::TransitionBatch& batch = transitions_->sample(batch_size, agent_->rng());
    sums_.add(algo_ == Algo::Bc ? agent_->behaviour_cloning_update(batch) : agent_->update_on(batch));
    ++step_;
    if (step_ % every == 0 || step_ == total) {
      const train::EvalResult ev = evaluate();
      last_success_ = ev.success_rate;
      train::append_text(run_.metrics(), train::csv_row(metrics_columns(), ev));
      ++metric_rows_;
      sums_ = {};
    }
    if (step_ >= next_save_ || step_ == total) {
      while (next_save_ <= step_) next_save_ += save_every;
      save_checkpoint();
    }
    if (step_ % 100 == 0 || step_ == total)
      progress.update(step_, "success " + (std::isnan(last_success_) ? std::string("-") : train::csv_number(last_success_)));
  }
  if (stopped) save_checkpoint();
  progress.finish(stopped ? "stopped" : "");
  train::TrainResult r;
  r.steps = step_;
  r.final_success = last_success_;
  r.wall_s = wall_seconds();
  r.stopped = stopped;
  return r;
}

train::EvalResult OfflineRun::evaluate() {
  train::EvalResult r;
  r.success_rate = r.mean_true_return = r.mean_learned_return = NAN;
  if (!eval_env_) return r;
  const train::Policy policy = [this](const float* obs, float* action) { agent_->act(obs, action, false); };
  r = train::evaluate_policy(*eval_env_, policy, static_cast<uint64_t>(config_.get_int("seed")),
                             static_cast<int>(config_.get_int("num_eval_episodes")), {}, "", false);
  r.checkpoint_step = step_;
  return r;
}

std::vector<train::Column<train::EvalResult>> OfflineRun::metrics_columns() const {
  using Eval = const train::EvalResult&;
  const auto num = train::csv_number;
  const auto seconds_here = [this] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(); };
  return {
      {"step", [this](Eval) { return std::to_string(step_); }},
      {"eval_success", [=](Eval e) { return num(e.success_rate); }},
      {"eval_return_true", [=](Eval e) { return num(e.mean_true_return); }},
      {"value_loss", [=](Eval) { return num(algo_ == Algo::Bc ? NAN : sums_.mean(sums_.value_loss)); }},
      {"critic_loss", [=](Eval) { return num(algo_ == Algo::Bc ? NAN : sums_.mean(sums_.critic_loss)); }},
      {"actor_loss", [=](Eval) { return num(sums_.mean(sums_.actor_loss)); }},
      {"mean_advantage", [=](Eval) { return num(algo_ == Algo::Bc ? NAN : sums_.mean(sums_.advantage)); }},
      {"mean_weight", [=](Eval) { return num(sums_.mean(sums_.weight)); }},
      {"wall_s", [=](Eval) { return num(wall_before_ + seconds_here()); }},
      {"updates_per_s", [=](Eval) { const double s = seconds_here(); return num(s > 0 ? (step_ - start_step_) / s : NAN); }},
  };
}

std::vector<train::StateField> OfflineRun::checkpoint_fields() {
  return {
      train::plain_field("step", step_),
      train::plain_field("metric_rows", metric_rows_),
      train::plain_field("next_save", next_save_),
      {"wall_s", [this] { return json(wall_seconds()); }, [this](const json& j) { wall_before_ = j.get<double>(); }},
      train::array_field("sums", true, sums_.updates, sums_.value_loss, sums_.critic_loss, sums_.actor_loss,
                         sums_.advantage, sums_.weight),
      train::rng_field("agent_rng", agent_->rng()),
  };
}

void OfflineRun::save_checkpoint() {
  run_.save_checkpoint([&](const fs::path& dir) {
    torch::serialize::OutputArchive a, agent;
    agent_->save(agent);
    a.write("agent", agent);
    reward::save_archive_file(a, (dir / "state.pt").string());
    write_file_atomic((dir / "state.json").string(), train::save_state(checkpoint_fields()).dump(1) + "\n");
  });
}

void OfflineRun::load_checkpoint() {
  const fs::path dir = run_.latest_checkpoint(), state_file = dir / "state.json";
  torch::serialize::InputArchive a, agent;
  reward::load_archive_file(a, (dir / "state.pt").string());
  a.read("agent", agent);
  agent_->load(agent);
  train::load_state(checkpoint_fields(), read_json_file(state_file.string()), state_file.string());
}

void OfflineRun::write_start_files() {
  config_.save(run_.config().string());
  write_file_atomic(run_.metrics().string(), train::csv_header(metrics_columns()));
  const json info{{"kind", "offline"},
                  {"task", eval_env_ ? config_.get_string("task") : std::string("none")},
                  {"method", method_name(config_)},
                  {"algo", config_.get_string("algo")},
                  {"reward", algo_ == Algo::Bc ? "none (behaviour cloning)" : config_.get_string("reward")},
                  {"group", config_.get_string("report_group")},
                  {"seed", config_.get_int("seed")},
                  {"data", data_info_}};
  write_file_atomic(run_.run_info().string(), info.dump(2) + "\n");
}

}  // namespace

ConfigSchema offline_train_config_schema() {
  ConfigSchema s = env::env_config_schema();
  s.add_string("data", "", "the demonstration dataset (robomimic HDF5; erlvlm env collect writes one)")
      .add_string("algo", "iql", "iql (Implicit Q-Learning) or bc (behaviour cloning, the same policy network)",
                  {"iql", "bc"})
      .add_string("reward", "learned",
                  "IQL's reward: learned (rewards_learned, from erlvlm offline relabel), sparse (1 at a successful "
                  "demo's last step) or env (the dataset's rewards)",
                  {"learned", "sparse", "env"})
      .add_bool("reward_normalize", true,
                "reward=learned: rescale the learned reward to [0, 1] over the dataset (the rating objective "
                "fixes no scale)")
      .add_double("reward_scale", 1.0, "every reward is multiplied by this (after reward_normalize)")
      .add_string("report_group", "", "the group erlvlm report draws this run in (default: its task and method)")
      .add_string("state_key", "state", "obs/<key> the policy, critics and value net read")
      .add_int("num_train_steps", 100000, "gradient steps (the paper's robot table: 100,000)")
      .add_int("eval_frequency", 5000, "steps between evaluations in the simulator")
      .add_int("num_eval_episodes", 10, "episodes per evaluation (success rate over them)")
      .add_int("save_interval", 5000, "steps between checkpoints")
      .add_int("seed", 1, "seed of the networks, the batches and the evaluation starts")
      .add_int("threads", 1, "compute threads (0 = every core)")
      .add_bool("show_progress", true, "progress line on stderr")
      .add_int("iql.hidden", 256, "hidden units of the policy, critics and value net")
      .add_int("iql.layers", 2, "hidden layers")
      .add_double("iql.lr", 1e-4, "learning rate of every net (Adam)")
      .add_double("iql.discount", 0.99, "discount")
      .add_double("iql.expectile", 0.7, "tau of V's expectile regression (0.5: the mean)")
      .add_double("iql.beta", 3.0, "inverse temperature of the advantage weights")
      .add_double("iql.max_weight", 100.0, "advantage weights are clipped to [0, max_weight]")
      .add_double("iql.target_tau", 0.005, "Polyak rate of the target critics")
      .add_int("iql.batch_size", 256, "transitions per update")
      .add_bool("iql.discrete_gripper", false,
                "the last action dimension as a discrete gripper (open a <= 0, close a > 0) with a "
                "classifier head, its loss weighted by inverse class frequency over the dataset (the "
                "paper's robot gripper); for IQL and BC alike");
  return s;
}

Config resolve_offline_config(const std::vector<std::string>& yaml_files, const std::vector<std::string>& overrides) {
  Config c = Config::resolve(offline_train_config_schema(), yaml_files, overrides);
  const std::string& data = c.get_string("data");
  if (data.empty()) throw Error("offline train needs data=FILE.hdf5 (or --data)");
  if (!fs::is_regular_file(data)) throw Error("data=" + data + ": no such file");
  for (const char* key : {"num_train_steps", "eval_frequency", "num_eval_episodes", "save_interval", "iql.batch_size",
                          "iql.hidden"})
    if (c.get_int(key) < 1) throw Error(std::string(key) + " must be >= 1, got " + std::to_string(c.get_int(key)));
  if (c.get_int("iql.layers") < 0) throw Error("iql.layers must be >= 0");
  const double tau = c.get_double("iql.expectile"), lr = c.get_double("iql.lr");
  if (!(tau > 0 && tau < 1)) throw Error("iql.expectile must be in (0, 1), got " + std::to_string(tau));
  if (!(lr > 0)) throw Error("iql.lr must be > 0");
  if (!(c.get_double("iql.max_weight") > 0)) throw Error("iql.max_weight must be > 0");
  const double d = c.get_double("iql.discount"), pt = c.get_double("iql.target_tau");
  if (!(d >= 0 && d <= 1)) throw Error("iql.discount must be in [0, 1]");
  if (!(pt > 0 && pt <= 1)) throw Error("iql.target_tau must be in (0, 1]");
  if (!std::isfinite(c.get_double("reward_scale")) || !std::isfinite(c.get_double("iql.beta")))
    throw Error("reward_scale and iql.beta must be finite");
  return c;
}

std::vector<float> step_rewards(const data::Dataset& dataset, RewardSource source, const std::string& origin) {
  std::vector<float> out;
  out.reserve(static_cast<size_t>(dataset.total_steps()));
  bool success_known = false;
  for (const auto& d : dataset.demos)
    success_known = success_known || d.attributes.contains("success") || d.per_step.count(data::kSuccessKey);
  for (const auto& d : dataset.demos) {
    const int64_t T = d.steps();
    if (source == RewardSource::Env) {
      out.insert(out.end(), d.rewards.begin(), d.rewards.end());
    } else if (source == RewardSource::Learned) {
      const auto it = d.per_step.find(kLearnedRewardKey);
      if (it == d.per_step.end())
        throw Error(origin + ": /data/" + d.name + "/" + kLearnedRewardKey +
                    ": missing (reward=learned needs the rewards of erlvlm offline relabel)");
      out.insert(out.end(), it->second.values.begin(), it->second.values.end());
    } else {
      bool success = !success_known;
      if (d.attributes.contains("success") && d.attributes["success"].is_boolean()) success = d.attributes["success"].get<bool>();
      else if (const auto s = d.per_step.find(data::kSuccessKey); s != d.per_step.end() && !s->second.values.empty())
        success = s->second.values.back() > 0.5f;
      for (int64_t t = 0; t < T; ++t) out.push_back(t == T - 1 && success ? 1.0f : 0.0f);
    }
  }
  return out;
}

train::TrainResult run_offline_training(const Config& config, const train::TrainOptions& options) {
  if (options.run_dir.empty()) throw Error("no run directory given");
  train::RunDir run = options.resume ? train::RunDir::resume(options.run_dir) : train::RunDir::create(options.run_dir);
  // Before the dataset is read: a resume goes on with the run's own settings.
  if (options.resume && run.has_checkpoint())
    train::check_resume_config(Config::resolve(offline_train_config_schema(), {run.config().string()}, {}), config,
                               may_change_on_resume, run.root(),
                               "only the schedule's length, evaluation, checkpoints and threads may change");
  OfflineRun r(config, options, std::move(run));
  return r.run();
}

}  // namespace erlvlm::offline
