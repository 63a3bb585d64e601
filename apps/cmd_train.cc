// erlvlm train | eval | report
#include <chrono>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <memory>

#include "commands.h"
#include "stop_signals.h"
#include "erlvlm/core/system.h"
#include "erlvlm/core/error.h"
#include "erlvlm/train/run_dir.h"
#include "erlvlm/train/train.h"

namespace erlvlm::cli {
namespace fs = std::filesystem;

namespace {

struct TrainArgs {
  std::vector<std::string> configs, overrides;
  std::string run_dir, resume;
  bool quiet = false;
};

std::string default_run_dir(const TrainArgs& a) {
  std::string stem = a.configs.empty() ? "run" : fs::path(a.configs.back()).stem().string();
  std::time_t t = std::time(nullptr);
  char stamp[32];
  std::strftime(stamp, sizeof stamp, "%Y%m%d-%H%M%S", std::gmtime(&t));
  return (fs::path("runs") / (stem + "-" + stamp)).string();
}

void run_train(const TrainArgs& a) {
  train::TrainOptions o;
  o.show_progress = !a.quiet;
  Config config = [&] {
    if (!a.resume.empty()) {
      if (!a.run_dir.empty() && fs::path(a.run_dir) != fs::path(a.resume))
        throw Error("--resume names the run directory; do not also pass a different --run-dir");
      o.run_dir = a.resume;
      o.resume = true;
      train::RunDir::check_resumable(a.resume);
      std::vector<std::string> files = a.configs;
      if (files.empty()) files.push_back((fs::path(a.resume) / "config.yaml").string());
      return train::resolve_train_config(files, a.overrides);
    }
    if (a.configs.empty()) throw Error("train needs --config PRESET (see configs/) or --resume RUN_DIR");
    o.run_dir = a.run_dir.empty() ? default_run_dir(a) : a.run_dir;
    return train::resolve_train_config(a.configs, a.overrides);
  }();
  o.should_stop = stop_on_signals();
  std::fprintf(stderr, "run directory: %s\n", o.run_dir.c_str());
  auto r = train::run_training(config, o);
  exit_if_stopped_by_signal(r, o.run_dir);  // a stopped run says so instead
  std::printf("trained %lld steps in %.0f s: final success rate %.2f, %lld queries spent, %lld ratings; run in %s\n",
              static_cast<long long>(r.steps), r.wall_s, r.final_success, static_cast<long long>(r.queries_spent),
              static_cast<long long>(r.ratings), o.run_dir.c_str());
}

}  // namespace

void register_train_commands(CLI::App& app) {
  auto args = std::make_shared<TrainArgs>();
  auto* train = app.add_subcommand("train", "train an agent from VLM (or synthetic) ratings: ERL-VLM's Algorithm 1");
  // One file per --config (repeatable): a greedy --config took `--config PRESET key=value` for
  // two files, so the README's own `--config configs/x.yaml method=rbrl` failed.
  train->add_option("--config", args->configs, "preset YAML file(s), e.g. configs/sweep-into-quick.yaml")
      ->allow_extra_args(false);
  train->add_option("--run-dir", args->run_dir, "run directory to create (default runs/<preset>-<time>)");
  train->add_option("--resume", args->resume, "continue the run in this directory from its last checkpoint");
  train->add_flag("--quiet", args->quiet, "no progress line");
  train->add_option("overrides", args->overrides,
                    "key=value settings, e.g. method=rbrl seed=2 teacher=openai teacher.model=qwen2-vl "
                    "(teacher=KIND means teacher.kind=KIND)");
  train->footer("Settings (key=value):\n" + train::train_config_schema().describe());
  train->callback([args] { run_train(*args); });

  auto eval_args = std::make_shared<std::pair<std::string, train::EvalOptions>>();
  auto* ev = app.add_subcommand("eval", "evaluate the last checkpoint of a run (deterministic policy)");
  ev->add_option("--run", eval_args->first, "run directory")->required();
  ev->add_option("--episodes", eval_args->second.episodes, "episodes");
  ev->add_option("--record", eval_args->second.record_dir, "write each episode's frames (PNG) into this folder");
  ev->callback([eval_args] {
    if (eval_args->second.episodes < 1)
      throw Error("--episodes must be >= 1, got " + std::to_string(eval_args->second.episodes));
    eval_args->second.show_progress = true;
    auto r = train::evaluate_run(eval_args->first, eval_args->second);
    if (r.reward_precision != r.run_reward_precision)
      std::printf("the run's reward inference was %s; this CPU has no AVX512-BF16, so the learned return is "
                  "computed in %s (within 3e-3 a frame)\n",
                  r.run_reward_precision.c_str(), r.reward_precision.c_str());
    std::printf("checkpoint at step %lld: success rate %.2f over %d episodes, mean true return %.1f, mean learned "
                "return %.2f\n",
                static_cast<long long>(r.checkpoint_step), r.success_rate, r.episodes, r.mean_true_return,
                r.mean_learned_return);
  });

  auto report_args = std::make_shared<std::pair<std::vector<std::string>, std::string>>();
  auto* rep = app.add_subcommand("report", "plot runs (gnuplot PNGs): success rate, ratings, learned reward");
  rep->add_option("runs", report_args->first,
                  "run directories or sweep directories (erlvlm sweep --out; several runs: grouped by task and method, "
                  "mean and spread over seeds)")->required();
  rep->add_option("--out", report_args->second, "output folder (default FIRST_RUN/report)");
  rep->callback([report_args] {
    std::string out = report_args->second.empty() ? (fs::path(report_args->first[0]) / "report").string()
                                                  : report_args->second;
    for (const auto& f : train::write_report(report_args->first, out)) std::printf("%s\n", f.c_str());
    // The numbers too: evaluation success per group (task, method) over its runs.
    std::printf("\n%s", erlvlm::read_file((fs::path(out) / "summary.csv").string()).c_str());
  });
}

}  // namespace erlvlm::cli
