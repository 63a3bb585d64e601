// The compressed frame store of the paper preset: zstd level 1 on rendered 224 px frames (as
// stored, planar), per frame. Compression runs at every env step; decompression at relabelling.
#include <benchmark/benchmark.h>

#include "erlvlm/env/env.h"
#include "erlvlm/train/frame_store.h"

using namespace erlvlm;

namespace {

// Ten frames along an expert sweep-into episode, planar uint8 as the loop keeps them.
const std::vector<std::vector<uint8_t>>& frames() {
  static std::vector<std::vector<uint8_t>> all = [] {
    const int64_t plane = 224 * 224;
    auto env = env::make_env(Config::resolve(env::env_config_schema(), {}, {"task=sweep-into"}));
    auto obs = env->reset(7);
    std::vector<std::vector<uint8_t>> out;
    for (int f = 0; f < 10; ++f) {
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

}  // namespace

BENCHMARK(BM_CompressFrame)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_DecompressFrame)->Unit(benchmark::kMicrosecond);
