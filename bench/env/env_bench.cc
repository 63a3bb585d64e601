// Env speed: steps per second against the bare physics (the same mj_step calls on the same
// model with the same actions), and render() cost at 224x224 in both quality modes.
//   bench_env --benchmark_filter=Step     (args: task index, 0 builtin / 1 metaworld)
#include <benchmark/benchmark.h>

#include <algorithm>
#include <filesystem>
#include <random>

#include "erlvlm/env/env.h"
#include "metaworld/sawyer_env.h"
#include "render/renderer.h"

namespace erlvlm::env {
namespace {

const std::string kMetaworldAssets = std::string(ERLVLM_SHARED_DIR) + "/metaworld/assets";

std::unique_ptr<Env> bench_env(benchmark::State& state, const std::vector<std::string>& extra = {}) {
  const std::string task = task_names().at(state.range(0));
  const bool metaworld = state.range(1) == 1;
  if (metaworld && !std::filesystem::exists(kMetaworldAssets + "/sawyer_xyz")) {
    state.SkipWithError("MetaWorld assets not found");
    return nullptr;
  }
  std::vector<std::string> overrides = {"task=" + task,
                                        metaworld ? "assets=metaworld:" + kMetaworldAssets : "assets=builtin"};
  overrides.insert(overrides.end(), extra.begin(), extra.end());
  state.SetLabel(task + (metaworld ? " metaworld" : " builtin"));
  return make_env(Config::resolve(env_config_schema(), {}, overrides));
}

// A fixed stream of uniform random actions, the same for both step benchmarks.
std::vector<std::vector<double>> random_actions(size_t n) {
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<std::vector<double>> actions(n, std::vector<double>(4));
  for (auto& a : actions)
    for (double& v : a) v = u(rng);
  return actions;
}

void BM_EnvStep(benchmark::State& state) {
  auto env = bench_env(state);
  if (!env) return;
  const auto actions = random_actions(500);
  env->reset(0);
  size_t t = 0;
  for (auto _ : state) {
    const StepResult& r = env->step(actions[t++]);
    benchmark::DoNotOptimize(r.reward);
    if (r.truncated) {
      state.PauseTiming();
      env->reset(0);
      t = 0;
      state.ResumeTiming();
    }
  }
  state.SetItemsProcessed(state.iterations());
}

// What step() cannot avoid: move the mocap target, set the gripper, 5 x mj_step. It follows
// the same trajectory as BM_EnvStep (bit for bit), so both meet the same contacts.
void BM_BarePhysics(benchmark::State& state) {
  auto env = bench_env(state);
  if (!env) return;
  const auto actions = random_actions(500);
  const metaworld::SawyerSim& sim = dynamic_cast<metaworld::SawyerEnv&>(*env).sim();
  env->reset(0);
  size_t t = 0;
  for (auto _ : state) {
    const std::vector<double>& a = actions[t++];
    for (int i = 0; i < 3; ++i)
      sim.d->mocap_pos[i] = std::clamp(sim.d->mocap_pos[i] + 0.01 * a[i], i == 1 ? 0.4 : i == 2 ? 0.05 : -0.5,
                                       i == 1 ? 1.0 : 0.5);
    const double hand_quat[4] = {1, 0, 1, 0};
    std::copy(hand_quat, hand_quat + 4, sim.d->mocap_quat);
    sim.d->ctrl[0] = a[3];
    sim.d->ctrl[1] = -a[3];
    for (int k = 0; k < metaworld::SawyerEnv::kFrameSkip; ++k) mj_step(sim.m, sim.d);
    if (t == actions.size()) {
      state.PauseTiming();
      env->reset(0);
      t = 0;
      state.ResumeTiming();
    }
  }
  state.SetItemsProcessed(state.iterations());
}

void BM_Render(benchmark::State& state, const char* quality) {
  if (!rendering_available()) {
    state.SkipWithError("no EGL");
    return;
  }
  auto env = bench_env(state, {std::string("render_quality=") + quality, "image_size=224"});
  if (!env) return;
  std::vector<double> obs = env->reset(0);
  for (int i = 0; i < 40; ++i) obs = env->step(env->expert_action(obs)).observation;
  env->render();  // creates the GPU context
  for (auto _ : state) benchmark::DoNotOptimize(env->render().pixels.data());
  state.SetItemsProcessed(state.iterations());
}

void all_tasks(benchmark::internal::Benchmark* b) {
  for (int task = 0; task < 3; ++task)
    for (int source = 0; source < 2; ++source) b->Args({task, source});
}

BENCHMARK(BM_EnvStep)->Apply(all_tasks)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_BarePhysics)->Apply(all_tasks)->Unit(benchmark::kMicrosecond);
// llvmpipe rasterises on its own threads: wall-clock time is the cost.
BENCHMARK_CAPTURE(BM_Render, fast, "fast")->Apply(all_tasks)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Render, full, "full")->Apply(all_tasks)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace erlvlm::env
