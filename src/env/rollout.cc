#include "erlvlm/env/rollout.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>

#include "erlvlm/core/error.h"
#include "erlvlm/core/progress.h"
#include "erlvlm/core/system.h"

namespace erlvlm::env {
namespace {

namespace fs = std::filesystem;

std::string numbered(const char* format, int n) {
  char buf[64];
  std::snprintf(buf, sizeof buf, format, n);
  return buf;
}

// Writes frames as they come and the two index files line by line.
class Recorder {
 public:
  explicit Recorder(const std::string& dir) : dir_(dir) {
    std::error_code ec;
    fs::create_directories(dir_, ec);
    if (ec) throw Error("cannot create record folder '" + dir + "': " + ec.message());
    index_.open(dir_ / "index.jsonl", std::ios::trunc);
    episodes_.open(dir_ / "episodes.jsonl", std::ios::trunc);
    if (!index_ || !episodes_) throw Error("cannot write index files in '" + dir + "'");
  }

  // Saves the frame and returns its path relative to the folder.
  std::string save_frame(int episode, int step, const Image& image) {
    const std::string episode_dir = numbered("episode_%03d", episode);
    const std::string relative = episode_dir + "/" + numbered("frame_%04d.png", step);
    if (step == 0) fs::create_directories(dir_ / episode_dir);
    save_png((dir_ / relative).string(), image);
    return relative;
  }

  void add_step(int episode, int step, const std::string& frame, const std::vector<double>& action,
                const StepResult& result) {
    nlohmann::json line = {{"episode", episode},
                           {"step", step},
                           {"frames", {frame}},
                           {"action", action},
                           {"reward", result.reward},
                           {"progress", result.info.progress},
                           {"success", result.info.success}};
    index_ << line.dump() << '\n';
  }

  void add_episode(int episode, const EpisodeSummary& s) {
    nlohmann::json line = {
        {"episode", episode}, {"return", s.episode_return}, {"success", s.success}, {"length", s.length}};
    episodes_ << line.dump() << '\n';
    index_.flush();
    episodes_.flush();
    if (!index_ || !episodes_) throw Error("writing the index files in '" + dir_.string() + "' failed");
  }

 private:
  fs::path dir_;
  std::ofstream index_, episodes_;
};

}  // namespace

Policy parse_policy(const std::string& name) {
  if (name == "expert") return Policy::Expert;
  if (name == "random") return Policy::Random;
  throw Error("unknown policy '" + name + "' (known: expert, random)");
}

double RolloutSummary::success_rate() const {
  if (episodes.empty()) return 0;
  int n = 0;
  for (const EpisodeSummary& e : episodes) n += e.success;
  return static_cast<double>(n) / episodes.size();
}

double RolloutSummary::mean_return() const {
  if (episodes.empty()) return 0;
  double total = 0;
  for (const EpisodeSummary& e : episodes) total += e.episode_return;
  return total / episodes.size();
}

RolloutSummary run_rollouts(Env& env, const RolloutOptions& options) {
  if (options.episodes < 1) throw Error("episodes must be at least 1, got " + std::to_string(options.episodes));
  std::unique_ptr<Recorder> recorder;
  if (!options.record_dir.empty()) recorder = std::make_unique<Recorder>(options.record_dir);
  std::mt19937_64 rng(options.seed);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  const int steps = env.max_episode_steps();
  Progress progress("rollout " + env.task(), static_cast<int64_t>(options.episodes) * steps, options.show_progress);

  RolloutSummary summary;
  std::vector<double> action(env.action_space().size());
  for (int episode = 0; episode < options.episodes; ++episode) {
    std::vector<double> obs = env.reset(options.seed + episode);
    if (recorder) recorder->save_frame(episode, 0, env.render());
    EpisodeSummary s;
    for (int step = 1; step <= steps; ++step) {
      if (options.policy == Policy::Expert) {
        action = env.expert_action(obs);
      } else {
        for (double& a : action) a = uniform(rng);
      }
      const StepResult& result = env.step(action);
      obs = result.observation;
      s.episode_return += result.reward;
      s.length = step;
      s.final_progress = result.info.progress;
      if (result.info.success && !s.success) s.first_success = step;
      s.success = s.success || result.info.success;
      if (recorder) recorder->add_step(episode, step, recorder->save_frame(episode, step, env.render()), action, result);
      if (result.terminated || result.truncated) break;
    }
    if (recorder) recorder->add_episode(episode, s);
    summary.episodes.push_back(s);
    progress.update(static_cast<int64_t>(episode + 1) * steps,
                    "success " + std::to_string(summary.success_rate()).substr(0, 4));
  }
  progress.finish();
  return summary;
}

}  // namespace erlvlm::env
