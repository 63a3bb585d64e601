#include "erlvlm/offline/collect.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>

#include "erlvlm/core/error.h"
#include "erlvlm/env/env.h"

namespace erlvlm::offline {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

enum class Kind { Expert, Partial, Failed, Random };

const char* kind_name(Kind kind) {
  switch (kind) {
    case Kind::Expert: return "expert";
    case Kind::Partial: return "partial";
    case Kind::Failed: return "failed";
    case Kind::Random: return "random";
  }
  return "?";
}

// SplitMix64's finaliser: independent 64-bit seeds from (seed, stream) pairs.
uint64_t mix(uint64_t seed, uint64_t stream) {
  uint64_t z = seed + 0x9E3779B97F4A7C15ull * (stream + 1);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

// The kinds of the episodes in order: the requested counts, shuffled by the seed.
std::vector<Kind> plan_kinds(const CollectSettings& s) {
  if (s.policy == "random") return std::vector<Kind>(static_cast<size_t>(s.episodes), Kind::Random);
  const int failed = static_cast<int>(std::lround(s.failed_fraction * s.episodes));
  const int partial = std::min(static_cast<int>(std::lround(s.partial_fraction * s.episodes)), s.episodes - failed);
  std::vector<Kind> kinds(static_cast<size_t>(s.episodes), Kind::Expert);
  std::fill_n(kinds.begin(), failed, Kind::Failed);
  std::fill_n(kinds.begin() + failed, partial, Kind::Partial);
  std::mt19937_64 generator(mix(s.seed, ~0ull));
  std::shuffle(kinds.begin(), kinds.end(), generator);
  return kinds;
}

// One operator: the episode's kind and its random choices.
class Operator {
 public:
  Operator(env::Env& env, const CollectSettings& s, Kind kind, uint64_t episode_seed)
      : env_(env), s_(s), kind_(kind), generator_(episode_seed) {
    const env::Space& space = env.action_space();
    for (size_t i = 0; i < space.size(); ++i) {
      low_.push_back(std::isfinite(space.low[i]) ? space.low[i] : -1.0);
      high_.push_back(std::isfinite(space.high[i]) ? space.high[i] : 1.0);
    }
    sigma_ = s.noise;
    if (kind == Kind::Failed) {
      failure_ = coin() ? "random" : "noisy_expert";
      sigma_ = s.failed_noise;
    }
    if (kind == Kind::Partial) after_stop_ = coin() ? "zero" : "noise";
  }

  // Partial episodes stop helping at a step drawn from the middle 20-80% of the steps the
  // noise-free expert needs from this start (`expert_success`: its first success, or -1).
  void plan_stop(int expert_success) {
    const int horizon = expert_success >= 0 ? expert_success : env_.max_episode_steps() / 2;
    const int lo = std::max(1, static_cast<int>(0.2 * horizon)), hi = std::max(lo, static_cast<int>(0.8 * horizon));
    stop_step_ = std::uniform_int_distribution<int>(lo, hi)(generator_);
  }

  std::vector<double> act(const std::vector<double>& observation, int step) {
    if (kind_ == Kind::Random || failure_ == "random") return uniform();
    if (kind_ == Kind::Partial && step >= stop_step_) {
      if (after_stop_ == "zero") return std::vector<double>(low_.size(), 0.0);
      return noisy(std::vector<double>(low_.size(), 0.0));
    }
    std::vector<double> action = env_.expert_action(observation);
    if (paused()) {
      // Holding still: no motion, the gripper kept as the expert has it (a sawyer action is
      // dx, dy, dz, gripper), so a held object is not dropped.
      std::fill(action.begin(), action.end() - 1, 0.0);
      return clipped(std::move(action));
    }
    return noisy(std::move(action));
  }

  json attributes() const {
    json a = {{"kind", kind_name(kind_)}};
    if (kind_ == Kind::Partial) {
      a["stop_step"] = stop_step_;
      a["after_stop"] = after_stop_;
    }
    if (kind_ == Kind::Failed) a["failure"] = failure_;
    return a;
  }

 private:
  bool coin() { return std::bernoulli_distribution(0.5)(generator_); }

  bool paused() {
    if (pause_left_ == 0 && s_.pause_max_steps > 0 && std::bernoulli_distribution(s_.pause_probability)(generator_))
      pause_left_ = std::uniform_int_distribution<int>(1, s_.pause_max_steps)(generator_);
    if (pause_left_ == 0) return false;
    --pause_left_;
    return true;
  }

  std::vector<double> noisy(std::vector<double> action) {
    if (sigma_ > 0) {
      std::normal_distribution<double> gauss(0.0, sigma_);
      for (double& a : action) a += gauss(generator_);
    }
    return clipped(std::move(action));
  }

  std::vector<double> clipped(std::vector<double> action) const {
    for (size_t i = 0; i < action.size(); ++i) action[i] = std::clamp(action[i], low_[i], high_[i]);
    return action;
  }

  std::vector<double> uniform() {
    std::vector<double> action(low_.size());
    for (size_t i = 0; i < action.size(); ++i) action[i] = std::uniform_real_distribution<double>(low_[i], high_[i])(generator_);
    return action;
  }

  env::Env& env_;
  const CollectSettings& s_;
  Kind kind_;
  std::mt19937_64 generator_;
  std::vector<double> low_, high_;
  double sigma_ = 0;
  std::string failure_, after_stop_;
  int stop_step_ = 0, pause_left_ = 0;
};

// Runs one episode from `reset_seed` with `op` and returns its first success step (or -1),
// recording it into `demo` when given. Without a demo nothing is rendered: a dry run, which
// takes the same trajectory (rendering leaves the simulation as it was).
int drive(env::Env& env, Operator& op, uint64_t reset_seed, int steps_after_success, data::Demo* demo) {
  data::FloatArray* state_obs = nullptr;
  data::ImageArray* images = nullptr;
  data::FloatArray *progress = nullptr, *success = nullptr;
  if (demo) {
    demo->action_dim = static_cast<int64_t>(env.action_space().size());
    state_obs = &demo->state_obs[data::kStateKey];
    state_obs->dim = static_cast<int64_t>(env.observation_space().size());
    images = &demo->image_obs[data::kImageKey];
    progress = &demo->per_step[data::kProgressKey];
    success = &demo->per_step[data::kSuccessKey];
  }
  std::vector<double> observation = env.reset(reset_seed);
  int first_success = -1;
  for (int t = 0; t < env.max_episode_steps(); ++t) {
    if (demo) {
      const Image frame = env.render();
      images->height = frame.height;
      images->width = frame.width;
      images->pixels.insert(images->pixels.end(), frame.pixels.begin(), frame.pixels.end());
      const std::vector<double> sim_state = env.state();
      demo->sim_states.dim = static_cast<int64_t>(sim_state.size());
      demo->sim_states.values.insert(demo->sim_states.values.end(), sim_state.begin(), sim_state.end());
      state_obs->values.insert(state_obs->values.end(), observation.begin(), observation.end());
    }
    const std::vector<double> action = op.act(observation, t);
    const env::StepResult& r = env.step(action);
    if (demo) {
      demo->actions.insert(demo->actions.end(), action.begin(), action.end());
      demo->rewards.push_back(static_cast<float>(r.reward));
      demo->dones.push_back(0);
      progress->values.push_back(static_cast<float>(r.info.progress));
      success->values.push_back(r.info.success ? 1.0f : 0.0f);
    }
    if (r.info.success && first_success < 0) first_success = t;
    if ((first_success >= 0 && t - first_success >= steps_after_success) || r.truncated || r.terminated) break;
    observation = r.observation;
  }
  if (demo) demo->dones.back() = 1;
  return first_success;
}

// A failed episode draws its operator again (dry runs) until one does not succeed, at most this often.
constexpr int kFailedAttempts = 8;

data::Demo run_episode(env::Env& env, const CollectSettings& s, Kind kind, int index) {
  const uint64_t reset_seed = mix(s.seed, 2 * static_cast<uint64_t>(index));
  const uint64_t operator_seed = mix(s.seed, 2 * static_cast<uint64_t>(index) + 1);
  int attempt = 0;
  if (kind == Kind::Failed)
    for (; attempt < kFailedAttempts - 1; ++attempt) {
      Operator trial(env, s, kind, mix(operator_seed, static_cast<uint64_t>(attempt)));
      if (drive(env, trial, reset_seed, 0, nullptr) < 0) break;
    }
  Operator op(env, s, kind, mix(operator_seed, static_cast<uint64_t>(attempt)));
  if (kind == Kind::Partial) {
    CollectSettings clean = s;
    clean.noise = clean.pause_probability = 0;
    Operator expert(env, clean, Kind::Expert, 0);
    op.plan_stop(drive(env, expert, reset_seed, 0, nullptr));
  }
  data::Demo demo;
  demo.name = data::demo_name(index);
  const int first_success = drive(env, op, reset_seed, s.steps_after_success, &demo);
  demo.attributes = op.attributes();
  demo.attributes["success"] = first_success >= 0;
  demo.attributes["first_success"] = first_success;
  demo.attributes["reset_seed"] = reset_seed;
  return demo;
}

[[noreturn]] void bad(const std::string& option, const std::string& what) {
  throw Error(option + " " + what);
}

std::string number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

}  // namespace

json CollectSettings::to_json() const {
  return {{"created_by", "erlvlm env collect"},
          {"episodes", episodes},
          {"policy", policy},
          {"noise", noise},
          {"partial_fraction", partial_fraction},
          {"failed_fraction", failed_fraction},
          {"failed_noise", failed_noise},
          {"pause_probability", pause_probability},
          {"pause_max_steps", pause_max_steps},
          {"steps_after_success", steps_after_success},
          {"seed", seed}};
}

void check_settings(const CollectSettings& s) {
  if (s.policy != "expert" && s.policy != "random") bad("--policy", "must be expert or random, got '" + s.policy + "'");
  if (s.episodes < 1) bad("--episodes", "must be at least 1, got " + std::to_string(s.episodes));
  auto non_negative = [](const char* option, double v) {
    if (!(v >= 0) || !std::isfinite(v)) bad(option, "must be a number >= 0, got " + number(v));
  };
  auto fraction = [](const char* option, double v) {
    if (!(v >= 0 && v <= 1)) bad(option, "must be in [0, 1], got " + number(v));
  };
  non_negative("--noise", s.noise);
  non_negative("--failed-noise", s.failed_noise);
  fraction("--partial", s.partial_fraction);
  fraction("--failed", s.failed_fraction);
  if (s.partial_fraction + s.failed_fraction > 1 + 1e-12)
    bad("--partial", "and --failed must sum to at most 1, got " + number(s.partial_fraction) + " + " +
                         number(s.failed_fraction));
  fraction("--pause-probability", s.pause_probability);
  if (s.pause_max_steps < 0) bad("--pause-max-steps", "must be >= 0, got " + std::to_string(s.pause_max_steps));
  if (s.steps_after_success < 0)
    bad("--steps-after-success", "must be >= 0, got " + std::to_string(s.steps_after_success));
}

json env_args_from_config(const Config& env_config) {
  json kwargs = json::object();
  for (const ConfigKey& key : env_config.schema().keys()) {
    const std::string& k = key.key;
    if (k == "task") continue;
    switch (key.type) {
      case ConfigType::Bool: kwargs[k] = env_config.get_bool(k); break;
      case ConfigType::Int: kwargs[k] = env_config.get_int(k); break;
      case ConfigType::Double: kwargs[k] = env_config.get_double(k); break;
      case ConfigType::String: kwargs[k] = env_config.get_string(k); break;
      case ConfigType::StringList: kwargs[k] = env_config.get_string_list(k); break;
      case ConfigType::DoubleList: kwargs[k] = env_config.get_double_list(k); break;
    }
  }
  return {{"env_name", env::canonical_task_name(env_config.get_string("task"))},
          {"type", kEnvType},
          {"env_kwargs", kwargs}};
}

std::string task_of_env_args(const json& env_args) {
  if (!env_args.is_object() || !env_args.contains("env_name") || !env_args["env_name"].is_string()) return "";
  const std::string name = env_args["env_name"].get<std::string>();
  for (const auto& t : env::task_names())
    if (name == t || name == t + "-v2") return t;
  return "";
}

Config env_config_from_env_args(const json& env_args, const std::string& origin) {
  if (!env_args.is_object() || env_args.value("type", json()) != kEnvType || !env_args.contains("env_name") ||
      !env_args["env_name"].is_string())
    throw Error(origin + ": env_args do not name an erlvlm env (type " + std::string(kEnvType) + " with env_name)");
  Config config(env::env_config_schema());
  config.set("task", json(env_args["env_name"]).dump(), origin);
  const json kwargs = env_args.value("env_kwargs", json::object());
  if (!kwargs.is_object()) throw Error(origin + ": env_args: env_kwargs must be a JSON object");
  for (const auto& [key, value] : kwargs.items()) {
    if (!config.schema().find(key)) throw Error(origin + ": env_kwargs: unknown env key '" + key + "'");
    config.set(key, value.dump(), origin);  // JSON is YAML: strings stay strings
  }
  return config;
}

data::Dataset collect_demonstrations(const Config& env_config, const CollectSettings& settings,
                                     const CollectProgress& progress) {
  check_settings(settings);
  std::unique_ptr<env::Env> env = env::make_env(env_config);
  data::Dataset dataset;
  dataset.env_args = env_args_from_config(env_config);
  dataset.attributes = settings.to_json();
  const std::vector<Kind> kinds = plan_kinds(settings);
  for (int i = 0; i < settings.episodes; ++i) {
    dataset.demos.push_back(run_episode(*env, settings, kinds[static_cast<size_t>(i)], i));
    if (progress) progress(i + 1, dataset.demos.back());
  }
  return dataset;
}

data::Dataset collect_to_file(const Config& env_config, const CollectSettings& settings, const std::string& out,
                              const CollectProgress& progress) {
  check_settings(settings);
  if (out.empty()) bad("--out", "must name the HDF5 file to write");
  const fs::path path(out);
  const fs::path folder = path.has_parent_path() ? path.parent_path() : fs::path(".");
  std::error_code ec;
  if (!fs::is_directory(folder, ec)) bad("--out", out + ": the folder " + folder.string() + " does not exist");
  if (fs::is_directory(path, ec)) bad("--out", out + " is a folder; name the HDF5 file to write");
  data::Dataset dataset = collect_demonstrations(env_config, settings, progress);
  data::write_hdf5(dataset, out);
  return dataset;
}

CollectSummary summarize(const data::Dataset& dataset) {
  CollectSummary s;
  for (const data::Demo& d : dataset.demos) {
    const std::string kind = d.attributes.value("kind", std::string("unknown"));
    const bool success = d.attributes.value("success", false);
    ++s.demos;
    ++s.demos_by_kind[kind];
    s.successes_by_kind[kind] += success;
    s.successes += success;
    s.steps += d.steps();
  }
  return s;
}

std::string CollectSummary::describe() const {
  std::string kinds;
  for (const auto& [kind, n] : demos_by_kind) {
    const auto it = successes_by_kind.find(kind);
    kinds += (kinds.empty() ? "" : ", ") + std::to_string(n) + " " + kind + " (" +
             std::to_string(it == successes_by_kind.end() ? 0 : it->second) + " succeeded)";
  }
  char rate[32];
  std::snprintf(rate, sizeof rate, "%.2f", success_rate());
  return std::to_string(demos) + " demos: " + kinds + "; success rate " + rate + ", " + std::to_string(steps) +
         " steps";
}

}  // namespace erlvlm::offline
