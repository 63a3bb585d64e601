#include "erlvlm/train/evaluation.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "erlvlm/core/progress.h"
#include "erlvlm/core/system.h"
#include "settings.h"

namespace erlvlm::train {
namespace fs = std::filesystem;

EvalResult evaluate_policy(env::Env& env, const Policy& policy, uint64_t seed, int episodes, const FrameReward& learned,
                           const std::string& record_dir, bool show_progress) {
  EvalResult r;
  r.episodes = episodes;
  std::vector<float> obs(env.observation_space().size()), act(env.action_space().size());
  std::vector<double> act_d(act.size());
  Progress progress("eval", episodes, show_progress);
  for (int e = 0; e < episodes; ++e) {
    const auto& o = env.reset(eval_episode_seed(seed, e));
    std::copy(o.begin(), o.end(), obs.begin());
    bool success = false, done = false;
    double ret = 0, learned_ret = 0;
    for (int t = 0; !done; ++t) {
      policy(obs.data(), act.data());
      std::copy(act.begin(), act.end(), act_d.begin());
      const auto& sr = env.step(act_d);
      success = success || sr.info.success;
      ret += sr.reward;
      done = sr.truncated || sr.terminated;
      std::copy(sr.observation.begin(), sr.observation.end(), obs.begin());
      if (!learned && record_dir.empty()) continue;
      const Image img = env.render();
      if (learned) learned_ret += learned(img);
      if (!record_dir.empty()) {
        char name[64];
        std::snprintf(name, sizeof name, "episode_%03d/frame_%04d.png", e, t);
        fs::create_directories((fs::path(record_dir) / name).parent_path());
        save_png((fs::path(record_dir) / name).string(), img);
      }
    }
    r.success_rate += success;
    r.mean_true_return += ret;
    r.mean_learned_return += learned_ret;
    progress.update(e + 1);
  }
  progress.finish();
  const int n = std::max(1, episodes);
  r.success_rate /= n;
  r.mean_true_return /= n;
  r.mean_learned_return = learned ? r.mean_learned_return / n : NAN;
  return r;
}

void write_expert_curve(env::Env& env, uint64_t seed, double progress_goal, const FrameReward& learned,
                        const fs::path& file) {
  const auto& o0 = env.reset(eval_episode_seed(seed, 0));
  std::vector<double> obs(o0.begin(), o0.end());
  double p_start = NAN;
  std::string csv = "t,progress,success,true_reward,learned_reward\n";
  bool done = false;
  for (int t = 0; !done; ++t) {
    const auto& sr = env.step(env.expert_action(obs));
    obs = sr.observation;
    if (std::isnan(p_start)) p_start = sr.info.progress;
    const double p = env::episode_progress(sr.info.progress, p_start, progress_goal);
    const double lr = learned ? learned(env.render()) : NAN;
    char line[160];
    std::snprintf(line, sizeof line, "%d,%.6f,%d,%.6f,%.6f\n", t, p, sr.info.success ? 1 : 0, sr.reward, lr);
    csv += line;
    done = sr.truncated || sr.terminated;
  }
  write_file_atomic(file.string(), csv);
}

}  // namespace erlvlm::train
