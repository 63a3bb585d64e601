// SAC gradient updates per second at the paper's MetaWorld sizes (obs 39, action 4, 3 x 256,
// batch 512), PEBBLE's state-entropy update with 1,000 and 10,000 stored states, and offline
// IQL's and BC's updates at the paper's robot batch (256; 2 x 256 nets).
// Arguments: OpenMP threads (oneDNN: the policies' sgemm) and OpenBLAS threads.
#include <benchmark/benchmark.h>

#include "erlvlm/compute/threads.h"
#include "erlvlm/rl/dense.h"
#include "erlvlm/rl/iql.h"
#include "erlvlm/rl/sac.h"

using namespace erlvlm::rl;

namespace {

void fill(ReplayBuffer& buf, int64_t n) {
  std::mt19937_64 rng(0);
  std::normal_distribution<float> g;
  std::vector<float> o(39), a(4), o2(39);
  for (int64_t i = 0; i < n; ++i) {
    for (auto& x : o) x = g(rng);
    for (auto& x : o2) x = g(rng);
    for (auto& x : a) x = std::tanh(g(rng));
    buf.add(o.data(), a.data(), g(rng), o2.data(), false, false);
  }
}

void BM_SacUpdate(benchmark::State& state) {
  erlvlm::compute::set_compute_threads(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
  ReplayBuffer buf(100000, 39, 4);
  fill(buf, 100000);
  SacAgent agent(39, 4, SacSettings{}, 1);
  int64_t step = 0;
  for (int i = 0; i < 5; ++i) agent.update(buf, ++step);
  for (auto _ : state) agent.update(buf, ++step);
  state.counters["updates/s"] = benchmark::Counter(1, benchmark::Counter::kIsIterationInvariantRate);
}

// Offline IQL (bench/reference/iql_reference.py restates it in PyTorch); BC: its policy step alone.
void BM_IqlUpdate(benchmark::State& state, bool cloning) {
  erlvlm::compute::set_compute_threads(static_cast<int>(state.range(0)), 1);
  ReplayBuffer buf(100000, 39, 4);
  fill(buf, 100000);
  IqlAgent agent(39, 4, IqlSettings{}, 1);
  const auto update = [&] {
    const TransitionBatch& b = buf.sample(agent.settings().batch_size, agent.rng());
    cloning ? agent.behaviour_cloning_update(b) : agent.update_on(b);
  };
  for (int i = 0; i < 5; ++i) update();
  for (auto _ : state) update();
  state.counters["updates/s"] = benchmark::Counter(1, benchmark::Counter::kIsIterationInvariantRate);
}

// The update as the training loop runs it: between two updates a render and the reward CNN
// stream tens of MB through the caches. Here 64 MB are written on every compute thread
// between updates (untimed), so each update starts with cold caches. Arg: OpenMP threads.
void BM_SacUpdateColdCaches(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  erlvlm::compute::set_compute_threads(threads);
  ReplayBuffer buf(100000, 39, 4);
  fill(buf, 100000);
  SacAgent agent(39, 4, SacSettings{}, 1);
  std::vector<std::vector<char>> junk(threads, std::vector<char>(64 << 20, 1));
  int64_t step = 0;
  for (int i = 0; i < 5; ++i) agent.update(buf, ++step);
  char sink = 0;
  for (auto _ : state) {
    state.PauseTiming();
    erlvlm::compute::run_per_core(threads, [&](int64_t k) {
      auto& j = junk[k];
      for (size_t i = 0; i < j.size(); i += 64) j[i] = static_cast<char>(j[i] + 1);
    });
    sink = static_cast<char>(sink + junk[0][0]);
    state.ResumeTiming();
    agent.update(buf, ++step);
  }
  benchmark::DoNotOptimize(sink);
  state.counters["updates/s"] = benchmark::Counter(1, benchmark::Counter::kIsIterationInvariantRate);
}

void BM_StateEntropyUpdate(benchmark::State& state) {
  erlvlm::compute::set_compute_threads(static_cast<int>(state.range(0)), static_cast<int>(state.range(2)));
  const int64_t stored = state.range(1);
  ReplayBuffer buf(stored, 39, 4);
  fill(buf, stored);
  SacAgent agent(39, 4, SacSettings{}, 1);
  int64_t step = 0;
  for (int i = 0; i < 3; ++i) agent.update_state_entropy(buf, ++step);
  for (auto _ : state) agent.update_state_entropy(buf, ++step);
  state.counters["updates/s"] = benchmark::Counter(1, benchmark::Counter::kIsIterationInvariantRate);
}

// One exploration action (batch 1 through the actor), as the loop takes at every step.
void BM_Act(benchmark::State& state) {
  erlvlm::compute::set_compute_threads(static_cast<int>(state.range(0)), -1);
  SacAgent agent(39, 4, SacSettings{}, 1);
  std::vector<float> obs(39, 0.1f), action(4);
  for (auto _ : state) agent.act(obs.data(), action.data(), true);
}
BENCHMARK(BM_Act)->ArgName("threads")->Arg(1)->Arg(2)->Unit(benchmark::kMicrosecond)->UseRealTime();

// One [512, 256] x [256, 256] product, SAC's commonest, on OpenBLAS (torch::mm, as Debian's
// libtorch runs it) or on oneDNN (rl::sgemm, what the policies use). Argument: threads.
void BM_Gemm(benchmark::State& state, bool onednn) {
  const int threads = static_cast<int>(state.range(0));
  erlvlm::compute::set_compute_threads(onednn ? threads : 1, onednn ? -1 : threads);
  auto a = torch::randn({512, 256}), b = torch::randn({256, 256}), c = torch::empty({512, 256});
  for (auto _ : state) {
    if (onednn)
      sgemm(a, b, c);
    else
      torch::mm_out(c, a, b);
  }
  state.counters["GFLOP/s"] = benchmark::Counter(2.0 * 512 * 256 * 256 * 1e-9,
                                                 benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK_CAPTURE(BM_Gemm, openblas, false)->ArgName("threads")->Arg(1)->Arg(2)->UseRealTime();
BENCHMARK_CAPTURE(BM_Gemm, onednn, true)->ArgName("threads")->Arg(1)->Arg(2)->UseRealTime();

}  // namespace

// Arguments: torch (OpenMP) threads, [stored states,] OpenBLAS threads.
BENCHMARK(BM_SacUpdate)->ArgNames({"omp", "blas"})->Args({1, 1})->Args({2, 1})->Args({1, 2})->Args({2, 2})
    ->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_IqlUpdate, iql, false)->ArgName("omp")->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_IqlUpdate, bc, true)->ArgName("omp")->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_SacUpdateColdCaches)->ArgName("omp")->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_StateEntropyUpdate)->ArgNames({"omp", "stored", "blas"})
    ->Args({1, 1000, 1})->Args({1, 10000, 1})->Args({1, 1000, 2})->Args({1, 10000, 2})->Args({2, 10000, 2})
    ->Unit(benchmark::kMillisecond)->UseRealTime();
