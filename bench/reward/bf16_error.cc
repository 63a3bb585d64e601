// bf16 inference against fp32 on a fitted reward model, where its error matters: along expert
// episodes at the paper's 224 px. Per task: expert episodes from random starts (MetaWorld's
// ranges), every second frame rated by its progress along the episode (3 classes at thirds, as
// the synthetic teacher's default thresholds at accuracy 1), a 3-member ensemble fitted in fp32
// on the first episodes' frames, then the held-out episodes' rewards (the ensemble's mean, as
// the loop uses it) in fp32 and in bf16. Prints, per held-out episode: the fp32 reward's spread
// (max - min), bf16's largest and mean error as a share of it, and the rank agreement of the
// two along the episode (Spearman's rho, Kendall's tau-b). Needs AVX512-BF16.
//   bench_reward_bf16_error [tasks, comma-separated] [fit episodes] [held-out episodes]
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <sstream>
#include <string>
#include <vector>

#include "erlvlm/compute/cpu_memory.h"
#include "erlvlm/compute/threads.h"
#include "erlvlm/core/config.h"
#include "erlvlm/core/system.h"
#include "erlvlm/env/env.h"
#include "erlvlm/reward/ensemble.h"
#include "erlvlm/reward/trainer.h"

using namespace erlvlm;

namespace {

constexpr int64_t kSize = 224;
constexpr int kMaxSteps = 300;  // the experts succeed well within this
constexpr int kFrameEvery = 2;

struct Episode {
  torch::Tensor frames;  // uint8 [T, 3, S, S]
  std::vector<double> progress;
};

Episode expert_episode(env::Env& env, uint64_t seed) {
  auto obs = env.reset(seed);
  std::vector<torch::Tensor> frames;
  Episode e;
  int succeeded_at = -1;
  for (int step = 0; step < kMaxSteps; ++step) {
    const auto& r = env.step(env.expert_action(obs));
    obs = r.observation;
    if (step % kFrameEvery != 0) continue;
    const Image img = env.render();
    auto hwc = torch::from_blob(const_cast<uint8_t*>(img.pixels.data()), {img.height, img.width, 3}, torch::kUInt8);
    frames.push_back(hwc.permute({2, 0, 1}).contiguous());
    e.progress.push_back(r.info.progress);
    if (r.info.success && succeeded_at < 0) succeeded_at = step;
    if (r.truncated || (succeeded_at >= 0 && step >= succeeded_at + 20)) break;  // a few frames of the task done
  }
  e.frames = torch::stack(frames);
  return e;
}

// 0, 1, 2 by thirds of the progress made along the episode.
std::vector<int64_t> ratings(const Episode& e) {
  const auto [lo, hi] = std::minmax_element(e.progress.begin(), e.progress.end());
  std::vector<int64_t> out;
  for (double p : e.progress) {
    const double x = *hi > *lo ? (p - *lo) / (*hi - *lo) : 0.0;
    out.push_back(x < 1.0 / 3 ? 0 : x < 2.0 / 3 ? 1 : 2);
  }
  return out;
}

std::vector<double> ranks(const std::vector<double>& v) {
  std::vector<size_t> order(v.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return v[a] < v[b]; });
  std::vector<double> r(v.size());
  for (size_t i = 0; i < order.size();) {  // ties share their mean rank
    size_t j = i;
    while (j + 1 < order.size() && v[order[j + 1]] == v[order[i]]) ++j;
    for (size_t k = i; k <= j; ++k) r[order[k]] = (static_cast<double>(i) + static_cast<double>(j)) / 2;
    i = j + 1;
  }
  return r;
}

double pearson(const std::vector<double>& a, const std::vector<double>& b) {
  const double ma = std::accumulate(a.begin(), a.end(), 0.0) / a.size();
  const double mb = std::accumulate(b.begin(), b.end(), 0.0) / b.size();
  double ab = 0, aa = 0, bb = 0;
  for (size_t i = 0; i < a.size(); ++i) ab += (a[i] - ma) * (b[i] - mb), aa += (a[i] - ma) * (a[i] - ma), bb += (b[i] - mb) * (b[i] - mb);
  return ab / std::sqrt(aa * bb);
}

double kendall_tau_b(const std::vector<double>& a, const std::vector<double>& b) {
  double concordant = 0, discordant = 0, ties_a = 0, ties_b = 0;
  for (size_t i = 0; i < a.size(); ++i)
    for (size_t j = i + 1; j < a.size(); ++j) {
      const double da = a[i] - a[j], db = b[i] - b[j];
      if (da == 0 && db == 0) continue;
      if (da == 0) ++ties_a;
      else if (db == 0) ++ties_b;
      else if ((da > 0) == (db > 0)) ++concordant;
      else ++discordant;
    }
  return (concordant - discordant) / std::sqrt((concordant + discordant + ties_a) * (concordant + discordant + ties_b));
}

std::vector<double> to_vector(const torch::Tensor& t) {
  auto c = t.to(torch::kFloat64).contiguous();
  return std::vector<double>(c.data_ptr<double>(), c.data_ptr<double>() + c.numel());
}

}  // namespace

int main(int argc, char** argv) {
  keep_freed_memory_for_reuse();
  compute::cache_large_cpu_blocks();
  flush_subnormals_to_zero();
  if (!cpu_has_native_bf16()) {
    std::fprintf(stderr, "bench_reward_bf16_error: bf16 inference needs AVX512-BF16 (cpu: %s)\n",
                 cpu_level_name(cpu_level()));
    return 1;
  }
  std::vector<std::string> tasks{"sweep-into", "drawer-open", "soccer"};
  if (argc > 1) {
    tasks.clear();
    std::stringstream list(argv[1]);
    for (std::string t; std::getline(list, t, ',');) tasks.push_back(t);
  }
  const int fit_episodes = argc > 2 ? std::stoi(argv[2]) : 3, held_out = argc > 3 ? std::stoi(argv[3]) : 2;
  compute::set_compute_threads(2);
  std::printf("| task | episode | frames | fit accuracy | fp32 spread | max err / spread | mean err / spread | "
              "Spearman | Kendall |\n|---|---|---|---|---|---|---|---|---|\n");
  for (const auto& task : tasks) {
    auto env = env::make_env(Config::resolve(env::env_config_schema(), {},
                                             {"task=" + task, "init=random", "image_size=" + std::to_string(kSize)}));
    std::vector<Episode> episodes;
    for (int e = 0; e < fit_episodes + held_out; ++e) episodes.push_back(expert_episode(*env, 100 + e));
    reward::RatedSegments data;
    std::vector<torch::Tensor> fit_frames;
    for (int e = 0; e < fit_episodes; ++e) {
      fit_frames.push_back(episodes[e].frames);
      const auto r = ratings(episodes[e]);
      data.labels.insert(data.labels.end(), r.begin(), r.end());
    }
    data.frames = torch::cat(fit_frames).unsqueeze(1);  // segments of one frame
    reward::NetSpec spec;
    spec.image_size = kSize;
    reward::RewardEnsemble ensemble(spec, 1);
    reward::FitSettings settings;
    settings.batch_size = 128;
    settings.max_passes = 20;
    reward::RewardTrainer trainer(ensemble, settings);
    const auto fit = trainer.fit(data);
    for (int e = fit_episodes; e < fit_episodes + held_out; ++e) {
      const auto& frames = episodes[e].frames;
      ensemble.set_inference_bf16(false);
      const auto f32 = to_vector(ensemble.mean_rewards(frames));
      ensemble.set_inference_bf16(true);
      const auto bf16 = to_vector(ensemble.mean_rewards(frames));
      const auto [lo, hi] = std::minmax_element(f32.begin(), f32.end());
      const double spread = *hi - *lo;
      double max_err = 0, sum_err = 0;
      for (size_t i = 0; i < f32.size(); ++i) max_err = std::max(max_err, std::abs(bf16[i] - f32[i])), sum_err += std::abs(bf16[i] - f32[i]);
      std::printf("| %s | %d | %zu | %.3f | %.4f | %.4f | %.5f | %.5f | %.5f |\n", task.c_str(), e - fit_episodes + 1,
                  f32.size(), fit.last().accuracy, spread, max_err / spread, sum_err / f32.size() / spread,
                  pearson(ranks(f32), ranks(bf16)), kendall_tau_b(f32, bf16));
      std::fflush(stdout);
    }
  }
  return 0;
}
