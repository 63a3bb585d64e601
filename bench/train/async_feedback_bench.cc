// A training run against a local OpenAI-compatible server that takes 2 s a request (a VLM's
// latency), synchronous and with async_feedback: the whole run's wall time, and what the loop
// stood still for. The server's answers depend only on the request's content (no ground truth),
// so this measures time, not learning; docs/PERFORMANCE.md has the learning side.
#include <benchmark/benchmark.h>
#include <stdlib.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "erlvlm/train/train.h"
#include "fake_vlm.h"

namespace {

using namespace erlvlm;
using namespace erlvlm::teacher::testing;
namespace fs = std::filesystem;

constexpr double kLatency = 2.0;  // seconds per request; a rating is two requests

// A column's sum over sessions.csv.
double column_sum(const fs::path& csv, const std::string& name) {
  std::ifstream in(csv);
  std::string line, cell;
  std::getline(in, line);
  int col = 0, at = -1;
  for (std::stringstream h(line); std::getline(h, cell, ','); ++col)
    if (cell == name) at = col;
  double sum = 0;
  while (std::getline(in, line)) {
    std::stringstream r(line);
    for (int c = 0; std::getline(r, cell, ','); ++c)
      if (c == at && !cell.empty()) sum += std::stod(cell);
  }
  return sum;
}

// drawer-open-quick from the fixed start with one evaluation episode (the preset's settings when
// docs/PERFORMANCE.md's figures were taken), cut to 10,000 steps: sessions at 3,000, 5,000, 7,000
// and 9,000, 30 queries each, 8 at a time.
void BM_TrainAgainstASlowVlm(benchmark::State& state) {
  const bool async = state.range(0) != 0;
  FakeVlm server([](const Recorded& r, int) {
    static const char* labels[] = {"Bad", "Average", "Good"};
    const size_t h = std::hash<std::string>{}(r.body.dump());
    Reply rep = openai_text(r.has_image ? std::string("The drawer looks ") + labels[h % 3] + "." : labels[h % 3]);
    rep.delay_s = kLatency;
    return rep;
  });
  setenv("ERLVLM_BENCH_KEY", "bench-key", 1);
  char scratch[] = "/tmp/erlvlm-bench-async-XXXXXX";
  const fs::path root = mkdtemp(scratch);
  for (auto _ : state) {
    const fs::path run = root / (async ? "async" : "sync");
    const Config c = train::resolve_train_config(
        {std::string(ERLVLM_SOURCE_DIR) + "/configs/drawer-open-quick.yaml"},
        {"num_train_steps=10000", "init=fixed", "num_eval_episodes=1", "teacher=openai",
         "teacher.base_url=" + server.url(), "teacher.model=stand-in",
         "teacher.api_key_env=ERLVLM_BENCH_KEY", "teacher.concurrency=8", "teacher.timeout_s=30",
         std::string("async_feedback=") + (async ? "true" : "false")});
    train::TrainOptions o;
    o.run_dir = run.string();
    o.show_progress = false;
    const auto r = train::run_training(c, o);
    state.counters["wall_s"] = r.wall_s;
    state.counters["stood_still_s"] = column_sum(run / "sessions.csv", "session_s");
    state.counters["answering_s"] = column_sum(run / "sessions.csv", "answer_s");
    state.counters["ratings"] = static_cast<double>(r.ratings);
  }
  fs::remove_all(root);
}
BENCHMARK(BM_TrainAgainstASlowVlm)->ArgName("async")->Arg(0)->Arg(1)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace
