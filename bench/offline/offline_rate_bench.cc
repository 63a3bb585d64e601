// `offline rate` end to end - choosing the frames, encoding them, the teacher's requests, the
// answer store, the rating dataset on disk - against a local OpenAI-compatible server that takes
// 50 ms a request, at several concurrency levels. latency_bound_per_s is what the server's
// latency alone allows: frames per second approach it while the client's own work is small.
#include <benchmark/benchmark.h>
#include <stdlib.h>

#include <filesystem>
#include <string>

#include "erlvlm/core/config.h"
#include "erlvlm/offline/rate.h"
#include "erlvlm/teacher/teacher.h"
#include "fake_vlm.h"

namespace {

using namespace erlvlm;
using namespace erlvlm::teacher::testing;
namespace fs = std::filesystem;

constexpr double kLatency = 0.05;
constexpr int kDemos = 2, kSteps = 48, kSide = 71;  // the offline presets' image size

// Demonstrations whose every frame differs (no two queries alike, none like another salt's).
data::Dataset demonstrations(int salt) {
  data::Dataset ds;
  for (int i = 0; i < kDemos; ++i) {
    data::Demo d;
    d.name = data::demo_name(i);
    d.action_dim = 1;
    data::FloatArray state;
    state.dim = 1;
    data::ImageArray frames;
    frames.height = frames.width = kSide;
    for (int t = 0; t < kSteps; ++t) {
      state.values.push_back(static_cast<float>(t));
      d.actions.push_back(0.5f);
      d.rewards.push_back(0);
      d.dones.push_back(t == kSteps - 1);
      const size_t first = frames.pixels.size();
      for (int p = 0; p < kSide * kSide * 3; ++p) frames.pixels.push_back(static_cast<uint8_t>(p * 7 + t * 31));
      // The first pixel tells the frames apart.
      frames.pixels[first] = static_cast<uint8_t>(salt), frames.pixels[first + 1] = static_cast<uint8_t>(i);
      frames.pixels[first + 2] = static_cast<uint8_t>(t);
    }
    d.state_obs["state"] = state;
    d.image_obs["image"] = frames;
    ds.demos.push_back(std::move(d));
  }
  return ds;
}

void BM_OfflineRate(benchmark::State& state) {
  const int concurrency = static_cast<int>(state.range(0));
  FakeVlm server([](const Recorded& r, int) {
    Reply rep = openai_text(r.has_image ? "The drawer is half open." : "Average");
    rep.delay_s = kLatency;
    return rep;
  });
  setenv("ERLVLM_BENCH_KEY", "bench-key", 1);
  char scratch[] = "/tmp/erlvlm-bench-rate-XXXXXX";
  const fs::path root = mkdtemp(scratch);
  const data::Dataset ds = demonstrations(0);
  offline::RateSettings settings;
  int64_t frames = 0, requests = 0, run = 0;
  for (auto _ : state) {
    state.PauseTiming();
    // A fresh answer store each time: every frame is asked.
    ++run;
    const Config c = Config::resolve(
        teacher::teacher_config_schema(), {},
        {"teacher.kind=openai", "teacher.base_url=" + server.url(), "teacher.model=stand-in",
         "teacher.api_key_env=ERLVLM_BENCH_KEY", "teacher.cache_dir=" + (root / ("answers" + std::to_string(run))).string(),
         "teacher.concurrency=" + std::to_string(concurrency), "task_description=open the drawer"});
    auto teacher = teacher::make_teacher(c);
    reward::DatasetInfo info;
    info.num_ratings = c.get_int("num_ratings");
    info.rating_labels = teacher::resolve_labels(c);
    info.task_description = c.get_string("task_description");
    // Other frames first, to open the connections: the test server's listen backlog (5 in
    // Debian's cpp-httplib) makes many first connections wait for a SYN retransmit.
    offline::rate_dataset(demonstrations(static_cast<int>(run)), "warm-up", *teacher, info, settings,
                          (root / "warm-up").string(), true);
    const int before = server.count();
    state.ResumeTiming();
    frames += offline::rate_dataset(ds, "bench", *teacher, info, settings, (root / "ratings").string(), true).rated;
    requests += server.count() - before;
  }
  state.counters["frames_per_s"] = benchmark::Counter(static_cast<double>(frames), benchmark::Counter::kIsRate);
  state.counters["requests_per_frame"] = static_cast<double>(requests) / static_cast<double>(frames);
  state.counters["latency_bound_per_s"] = concurrency / kLatency / state.counters["requests_per_frame"];
  fs::remove_all(root);
}
BENCHMARK(BM_OfflineRate)->ArgName("concurrency")->Arg(1)->Arg(4)->Arg(8)->Arg(32)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace
