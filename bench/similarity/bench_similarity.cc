// Frames per second through a similarity model's image encoder (CLIP score's cost per step): a
// ViT-B/32-sized TorchScript encoder of random weights (make_vit_b32.py, written to a temporary
// folder at start), 224 px frames (CLIP's preprocessing included), batch 1 and 256. Argument:
// compute threads. Skipped where /usr/bin/python3 lacks torch.
#include <benchmark/benchmark.h>

#include <unistd.h>

#include <cstdlib>
#include <filesystem>

#include "erlvlm/compute/threads.h"
#include "erlvlm/similarity/similarity_model.h"

namespace {
namespace fs = std::filesystem;
using erlvlm::similarity::ModelKind;
using erlvlm::similarity::SimilarityModel;

// The model, made once per process; null when the script cannot run.
SimilarityModel* vit_b32() {
  static std::unique_ptr<SimilarityModel> model = [] {
    const fs::path dir = fs::temp_directory_path() / ("erlvlm_bench_vit_b32_" + std::to_string(::getpid()));
    const std::string command = "/usr/bin/python3 '" + std::string(ERLVLM_SOURCE_DIR) +
                                "/bench/similarity/make_vit_b32.py' '" + dir.string() + "' > /dev/null";
    std::unique_ptr<SimilarityModel> m;
    if (std::system(command.c_str()) == 0) m = std::make_unique<SimilarityModel>(dir.string(), ModelKind::Image);
    std::error_code ec;
    fs::remove_all(dir, ec);  // loaded: the files are no longer needed
    return m;
  }();
  return model.get();
}

// Args: threads, batch.
void BM_ClipScore(benchmark::State& state) {
  SimilarityModel* model = vit_b32();
  if (!model) return state.SkipWithError("make_vit_b32.py failed: /usr/bin/python3 needs Debian's python3-torch");
  erlvlm::compute::set_compute_threads(static_cast<int>(state.range(0)));
  const int64_t batch = state.range(1);
  torch::manual_seed(0);
  const auto frames = torch::randint(0, 256, {batch, 3, 224, 224}, torch::kInt64).to(torch::kUInt8);
  for (int i = 0; i < 2; ++i) model->frame_scores(frames, batch);  // warm-up: the TorchScript executor profiles, then optimises
  for (auto _ : state) benchmark::DoNotOptimize(model->frame_scores(frames, batch));
  state.SetItemsProcessed(state.iterations() * batch);
}
BENCHMARK(BM_ClipScore)
    ->ArgNames({"threads", "batch"})
    ->Args({1, 1})
    ->Args({2, 1})
    ->Args({1, 256})
    ->Args({2, 256})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
