// Reward-model speed: one fit step of a 3-member ensemble at batch 512 on 224x224 images,
// inference at batch 1 and 256 (argument: compute threads), and each layer of the bf16
// inference's hand-written convolutions on one core.
// ERLVLM_DEFAULT_MALLOC=1 runs with glibc's default allocator settings, for comparison;
// ERLVLM_NO_BLOCK_CACHE=1 keeps glibc's freed memory (mallopt) but not libtorch's large blocks.
#include <benchmark/benchmark.h>

#include <sys/resource.h>

#include <cstdlib>

#include "erlvlm/core/system.h"
#include "erlvlm/compute/cpu_memory.h"
#include "erlvlm/compute/threads.h"
#include "erlvlm/reward/ensemble.h"
#include "erlvlm/reward/trainer.h"
#include "conv_infer_kernel.h"
#include "conv_grad_kernel.h"
#include "kernel_level.h"

using namespace erlvlm::reward;
using erlvlm::compute::set_compute_threads;

namespace {

// Minor page faults so far: fresh pages cost ~13 us each on this VM, so faults per step show
// whether the allocator reuses memory.
double minor_faults() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_minflt);
}

RatedSegments random_segments(int64_t n, int64_t size) {
  torch::manual_seed(0);
  RatedSegments s;
  s.frames = torch::randint(0, 256, {n, 1, 3, size, size}, torch::kInt64).to(torch::kUInt8);
  s.num_classes = 3;
  for (int64_t i = 0; i < n; ++i) s.labels.push_back(i % 7 == 0 ? 2 : i % 3 == 0 ? 1 : 0);
  return s;
}

// Args: threads, bf16 (reward_fit_precision=bf16; skipped without AVX512-BF16).
void BM_FitStep(benchmark::State& state) {
  set_compute_threads(static_cast<int>(state.range(0)));
  const int64_t batch = 512;
  static RatedSegments data = random_segments(batch, 224);
  NetSpec spec;
  RewardEnsemble ensemble(spec);
  FitSettings settings;
  settings.bf16 = state.range(1) != 0;
  if (settings.bf16 && !erlvlm::cpu_has_native_bf16()) return state.SkipWithError("no AVX512-BF16 on this CPU");
  RewardTrainer trainer(ensemble, settings);
  std::vector<int64_t> idx(batch);
  for (int64_t i = 0; i < batch; ++i) idx[i] = i;
  std::vector<std::vector<int64_t>> batches(3, idx);
  std::vector<double> weights{1.0, 1.5, 2.0};
  trainer.step(data, batches, weights);  // warm-up: allocator, oneDNN primitives
  const double faults_before = minor_faults();
  for (auto _ : state) benchmark::DoNotOptimize(trainer.step(data, batches, weights));
  state.counters["faults/step"] = benchmark::Counter(minor_faults() - faults_before, benchmark::Counter::kAvgIterations);
  state.counters["segments/s"] = benchmark::Counter(static_cast<double>(batch), benchmark::Counter::kIsIterationInvariantRate);
}

// Args: threads, batch, bf16 (reward_infer_precision=bf16; skipped without AVX512-BF16).
void BM_Inference(benchmark::State& state) {
  set_compute_threads(static_cast<int>(state.range(0)));
  const int64_t batch = state.range(1);
  NetSpec spec;
  RewardEnsemble ensemble(spec);
  if (state.range(2) != 0) {
    if (!erlvlm::cpu_has_native_bf16()) return state.SkipWithError("no AVX512-BF16 on this CPU");
    ensemble.set_inference_bf16(true);
  }
  torch::manual_seed(1);
  auto images = torch::randint(0, 256, {batch, 3, 224, 224}, torch::kInt64).to(torch::kUInt8);
  ensemble.mean_rewards(images, batch);
  const double faults_before = minor_faults();
  for (auto _ : state) benchmark::DoNotOptimize(ensemble.mean_rewards(images, batch));
  state.counters["faults/call"] = benchmark::Counter(minor_faults() - faults_before, benchmark::Counter::kAvgIterations);
  state.counters["images/s"] = benchmark::Counter(static_cast<double>(batch), benchmark::Counter::kIsIterationInvariantRate);
}

// One layer of the 224 px net by hand, one image. Args: the layer (0: conv1 of one member, as a
// float fit runs it; 1: conv1 of the 3 members' filters at once, as inference does; 2-4),
// bf16 (1) or float (0).
template <typename T>
void run_conv_layer(benchmark::State& state) {
  struct Shape { int64_t channels, filters, kernel, stride, input, banks; };
  const Shape shapes[] = {{3, 16, 5, 3, 224, 1}, {3, 16, 5, 3, 224, 3}, {16, 32, 3, 2, 74, 1}, {32, 64, 3, 2, 36, 1}, {64, 128, 3, 2, 17, 1}};
  const Shape s = shapes[state.range(0)];
  const auto dtype = kernels::ConvRelu<T>::kBf16 ? torch::kBFloat16 : torch::kFloat32;
  torch::manual_seed(2);
  auto weights = torch::randn({s.banks, s.filters, s.channels, s.kernel, s.kernel}) * 0.05;
  auto biases = torch::randn({s.banks, s.filters}) * 0.1;
  std::vector<const float*> w, b;
  for (int64_t k = 0; k < s.banks; ++k) w.push_back(static_cast<const float*>(weights[k].data_ptr())), b.push_back(static_cast<const float*>(biases[k].data_ptr()));
  kernels::ConvRelu<T> conv;
  conv.pack(w, b, s.filters, s.channels, s.kernel, s.stride);
  auto image = torch::rand({s.input, s.input, s.channels}).to(dtype);
  const int64_t side = conv.output_size(s.input);
  auto out = torch::empty({s.banks, side, side, s.filters}, dtype);
  std::vector<T*> outs;
  for (int64_t k = 0; k < s.banks; ++k) outs.push_back(static_cast<T*>(out[k].data_ptr()));
  const auto* in = static_cast<const T*>(image.data_ptr());
  for (auto _ : state) conv.run(in, 1, s.input, s.input, outs.data());
  const double flops = 2.0 * s.banks * side * side * s.filters * s.channels * s.kernel * s.kernel;
  state.counters["GFLOP/s"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

void BM_ConvLayer(benchmark::State& state) {
  const bool bf16 = state.range(1) != 0;
  if (kernels::level() < kernels::level_for(bf16)) return state.SkipWithError("this CPU level lacks the kernels' instructions");
  if (bf16) return run_conv_layer<uint16_t>(state);
  run_conv_layer<float>(state);
}

// One of the 224 px net's layers (1-4) for 64 images, on one thread: its input, weights and
// output gradient, and the FLOPs of one of its gradients.
struct LayerGradients {
  struct Shape { int64_t channels, filters, kernel, stride, input; };
  Shape s;
  int64_t n = 64, side;
  torch::Tensor x, w, dy;
  explicit LayerGradients(int64_t layer) {
    const Shape shapes[] = {{3, 16, 5, 3, 224}, {16, 32, 3, 2, 74}, {32, 64, 3, 2, 36}, {64, 128, 3, 2, 17}};
    s = shapes[layer - 1];
    side = (s.input - s.kernel) / s.stride + 1;
    torch::set_num_threads(1);
    torch::manual_seed(3);
    x = torch::rand({n, s.channels, s.input, s.input}).contiguous(torch::MemoryFormat::ChannelsLast);
    w = (torch::randn({s.filters, s.channels, s.kernel, s.kernel}) * 0.1).contiguous(torch::MemoryFormat::ChannelsLast);
    dy = torch::randn({n, s.filters, side, side}).contiguous(torch::MemoryFormat::ChannelsLast);
  }
  double flops() const { return 2.0 * n * side * side * s.filters * s.channels * s.kernel * s.kernel; }
};

// One layer's weight and bias gradients, by hand (arg 1 = 1) or by oneDNN through torch's
// convolution_backward (0). Args: the layer (1-4), by hand.
void BM_ConvWeightGrad(benchmark::State& state) {
  const bool by_hand = state.range(1) != 0;
  if (by_hand && kernels::level() < kernels::level_for(false)) return state.SkipWithError("neither AVX-512 nor AVX2 at this CPU level");
  const LayerGradients l(state.range(0));
  const auto& s = l.s;
  auto dw = torch::empty({s.filters, s.kernel, s.kernel, s.channels}), db = torch::empty({s.filters});
  for (auto _ : state) {
    if (by_hand) {
      kernels::conv_weight_grad(l.x.data_ptr<float>(), l.dy.data_ptr<float>(), l.n, s.input, s.input, s.channels,
                                s.filters, s.kernel, s.stride, dw.data_ptr<float>(), db.data_ptr<float>());
    } else {
      benchmark::DoNotOptimize(at::convolution_backward(l.dy, l.x, l.w, std::vector<int64_t>{s.filters},
                                                        {s.stride, s.stride}, {0, 0}, {1, 1}, false, {0, 0}, 1,
                                                        {false, true, true}));
    }
  }
  state.counters["GFLOP/s"] = benchmark::Counter(l.flops() * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

}  // namespace

BENCHMARK(BM_ConvWeightGrad)->ArgNames({"layer", "by_hand"})->ArgsProduct({{1, 2, 3, 4}, {0, 1}})
    ->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ConvLayer)->ArgNames({"layer", "bf16"})->ArgsProduct({{0, 1, 2, 3, 4}, {0, 1}})
    ->Unit(benchmark::kMicrosecond)->UseRealTime();
BENCHMARK(BM_FitStep)->ArgNames({"threads", "bf16"})->Args({1, 0})->Args({2, 0})->Args({1, 1})->Args({2, 1})->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(5);
BENCHMARK(BM_Inference)->ArgNames({"threads", "batch", "bf16"})
    ->Args({1, 1, 0})->Args({2, 1, 0})->Args({1, 256, 0})->Args({2, 256, 0})
    ->Args({1, 1, 1})->Args({1, 256, 1})->Args({2, 256, 1})
    ->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2);

int main(int argc, char** argv) {
  auto set = [](const char* name) { const char* v = std::getenv(name); return v && std::string(v) == "1"; };
  erlvlm::flush_subnormals_to_zero();
  if (!set("ERLVLM_DEFAULT_MALLOC")) {
    erlvlm::keep_freed_memory_for_reuse();
    if (!set("ERLVLM_NO_BLOCK_CACHE")) erlvlm::compute::cache_large_cpu_blocks();
  }
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
