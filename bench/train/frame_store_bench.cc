// The compressed frame store of the paper preset: zstd level 1 on rendered 224 px frames (as
// stored, planar), per frame. Compression runs at every env step; decompression at relabelling,
// which BM_Relabel times whole, as the loop runs it.
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include "erlvlm/core/system.h"
#include "erlvlm/env/env.h"
#include "erlvlm/reward/ensemble.h"
#include "erlvlm/train/frame_store.h"

using namespace erlvlm;

namespace {

// Ten frames along an expert sweep-into episode, planar uint8 as the loop keeps them: its
// first, then every 15th step's (the arm comes into view and pushes the cube into the hole).
const std::vector<std::vector<uint8_t>>& frames() {
  static std::vector<std::vector<uint8_t>> all = [] {
    const int64_t plane = 224 * 224;
    auto env = env::make_env(Config::resolve(env::env_config_schema(), {}, {"task=sweep-into"}));
    auto obs = env->reset(7);
    std::vector<std::vector<uint8_t>> out;
    for (int f = 0; f < 10; ++f) {
      if (f > 0)
        for (int k = 0; k < 15; ++k) obs = env->step(env->expert_action(obs)).observation;
      Image img = env->render();
      std::vector<uint8_t> chw(3 * plane);
      for (int64_t p = 0; p < plane; ++p)
        for (int c = 0; c < 3; ++c) chw[c * plane + p] = img.pixels[p * 3 + c];
      out.push_back(std::move(chw));
    }
    return out;
  }();
  return all;
}

void BM_CompressFrame(benchmark::State& state) {
  const auto& f = frames();
  train::CompressedFrames store(10, static_cast<int64_t>(f[0].size()));
  int64_t i = 0;
  for (auto _ : state) {
    store.put(i % 10, f[i % 10].data());
    ++i;
  }
  state.counters["KB/frame"] = static_cast<double>(store.compressed_bytes()) / 10 / 1024;
}

void BM_DecompressFrame(benchmark::State& state) {
  const auto& f = frames();
  train::CompressedFrames store(10, static_cast<int64_t>(f[0].size()));
  for (int i = 0; i < 10; ++i) store.put(i, f[i].data());
  std::vector<uint8_t> out(f[0].size());
  int64_t i = 0;
  for (auto _ : state) store.get(i++ % 10, out.data());
}

// The paper preset's relabelling of 2,048 stored frames (the 10 above, in turn), per frame:
// chunks of reward_infer_batch (256) slots decoded on every core, then the 3 members' rewards
// at 224 px in float (the paper preset's reward_infer_precision=auto on a CPU without
// AVX512-BF16; bf16:1 where it has it). reference:1 as the loop runs it, with the first frame
// as the reward model's reference frame: 9 in 10 of these frames show the arm, where the
// early phases' frames mostly show nothing but the scene at rest (the reference itself, rated
// at no cost). compare.py divides its time by the 2,048 frames.
void BM_Relabel(benchmark::State& state) {
  const bool bf16 = state.range(1) != 0;
  if (bf16 && !cpu_has_native_bf16()) return state.SkipWithError("no AVX512-BF16 on this CPU");
  const auto& f = frames();
  const int64_t count = 2048, batch = 256, frame_bytes = static_cast<int64_t>(f[0].size());
  compute::set_compute_threads(static_cast<int>(state.range(0)));
  train::CompressedFrames store(count, frame_bytes);
  for (int64_t slot = 0; slot < count; ++slot) store.put(slot, f[slot % 10].data());
  reward::RewardEnsemble ensemble{reward::NetSpec{}};
  ensemble.set_inference_bf16(bf16);
  if (state.range(2) != 0) ensemble.set_reference_frame(torch::from_blob(const_cast<uint8_t*>(f[0].data()), {3, 224, 224}, torch::kUInt8));
  auto slots = torch::arange(count, torch::kInt64);
  auto relabel_all = [&] {
    for (int64_t start = 0; start < count; start += batch) {
      auto chunk = torch::empty({batch, 3, 224, 224}, torch::kUInt8);
      store.get_many(slots.data_ptr<int64_t>() + start, batch, chunk.data_ptr<uint8_t>());
      benchmark::DoNotOptimize(ensemble.mean_rewards(chunk, batch));
    }
  };
  relabel_all();
  for (auto _ : state) relabel_all();
  state.counters["frames/s"] = benchmark::Counter(static_cast<double>(count), benchmark::Counter::kIsIterationInvariantRate);
}

}  // namespace

BENCHMARK(BM_CompressFrame)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_DecompressFrame)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Relabel)->ArgNames({"threads", "bf16", "reference"})->ArgsProduct({{1, 2}, {0, 1}, {0, 1}})
    ->Unit(benchmark::kMillisecond)->UseRealTime();
