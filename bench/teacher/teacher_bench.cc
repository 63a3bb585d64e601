// Throughput of the HTTP teacher against a local server with a fixed latency per request, at
// several concurrency levels: the speed-up should approach the concurrency (requests overlap;
// the client's own cost - PNG encoding, base64, JSON - is small next to a VLM's latency).
#include <benchmark/benchmark.h>

#include <random>

#include "erlvlm/core/config.h"
#include "erlvlm/teacher/client.h"
#include "erlvlm/teacher/teacher.h"
#include "fake_vlm.h"

namespace {

using namespace erlvlm;
using namespace erlvlm::teacher;
using namespace erlvlm::teacher::testing;

constexpr double kLatency = 0.05;  // seconds per request (two requests per segment)
constexpr int kSegments = 32;

void BM_RateSegments(benchmark::State& state) {
  const int concurrency = static_cast<int>(state.range(0));
  const int side = static_cast<int>(state.range(1));
  FakeVlm server([](const Recorded& r, int) {
    Reply rep = r.has_image ? gemini_text("The drawer is open.") : gemini_text("Good");
    rep.delay_s = kLatency;
    return rep;
  });
  setenv("ERLVLM_BENCH_KEY", "bench-key", 1);
  auto cfg = Config::resolve(teacher_config_schema(), {},
                             {"teacher.kind=gemini", "teacher.base_url=" + server.url(),
                              "teacher.api_key_env=ERLVLM_BENCH_KEY",
                              "teacher.concurrency=" + std::to_string(concurrency),
                              "task_description=The drawer is opened."});
  auto t = make_teacher(cfg);
  std::vector<Segment> segs(kSegments);
  for (int i = 0; i < kSegments; ++i) {
    Image img(side, side);
    for (size_t p = 0; p < img.pixels.size(); ++p) img.pixels[p] = static_cast<uint8_t>(p * 13 + i * 101);
    segs[i].frames = {img};
  }
  // Warm-up call: opens the workers' keep-alive connections (the teacher keeps them between
  // calls, as a trainer's sessions do). The fake server's listen backlog is small (5), so eight
  // simultaneous first connects can wait for a SYN retransmit (~1 s); that is not measured.
  t->rate(segs);
  int64_t ok = 0;
  for (auto _ : state) {
    auto answers = t->rate(segs);
    for (const auto& a : answers) ok += a.ok();
  }
  state.counters["segments_per_s"] =
      benchmark::Counter(static_cast<double>(kSegments) * state.iterations(), benchmark::Counter::kIsRate);
  state.counters["ok"] = static_cast<double>(ok) / state.iterations();
  state.counters["ideal_per_s"] = concurrency / (2 * kLatency);
}

BENCHMARK(BM_RateSegments)
    ->ArgNames({"concurrency", "image_side"})
    ->Args({1, 224})
    ->Args({8, 224})
    ->Args({8, 64})
    ->Args({1, 64})
    ->Iterations(3)
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

}  // namespace

namespace {

// The client's own CPU cost per single-image query: PNG encoding and base64 of one frame.
void BM_EncodeFrame(benchmark::State& state) {
  const int side = static_cast<int>(state.range(0));
  erlvlm::Image img(side, side);
  std::mt19937 rng(1);  // noise: the worst case for PNG (a real render compresses better)
  for (auto& px : img.pixels) px = static_cast<uint8_t>(rng());
  size_t bytes = 0;
  for (auto _ : state) {
    auto png = erlvlm::encode_png(img);
    auto b64 = erlvlm::teacher::base64_encode(png);
    bytes = b64.size();
    benchmark::DoNotOptimize(b64.data());
  }
  state.counters["base64_bytes"] = static_cast<double>(bytes);
}
BENCHMARK(BM_EncodeFrame)->Arg(224)->Unit(benchmark::kMillisecond);

}  // namespace
