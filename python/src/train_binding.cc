// erlvlm::train and erlvlm::offline as _erlvlm.train, _erlvlm.offline_*: the CLI's loops in-process,
// without the GIL, stopped cleanly by Ctrl-C (TrainOptions::should_stop, polled between steps:
// the loop saves a checkpoint and returns, then KeyboardInterrupt is raised here).
#include <functional>

#include "common.h"
#include "erlvlm/core/error.h"
#include "erlvlm/data/demonstrations.h"
#include "erlvlm/env/env.h"
#include "erlvlm/offline/collect.h"
#include "erlvlm/offline/offline_train.h"
#include "erlvlm/offline/relabel.h"
#include "erlvlm/train/run_dir.h"
#include "erlvlm/train/train.h"

namespace erlvlm::python {
namespace {

using Resolve = std::function<Config(const std::vector<std::string>&, const std::vector<std::string>&)>;
using RunLoop = std::function<train::TrainResult(const Config&, const train::TrainOptions&)>;

// As `erlvlm train` / `erlvlm offline train`: a resume takes the run's own config.yaml unless
// configs are given.
py::dict run(const Resolve& resolve, const RunLoop& loop, const std::vector<std::string>& configs,
             const std::vector<std::string>& overrides, const std::string& run_dir, bool resume, bool progress,
             int64_t stop_after_step) {
  if (run_dir.empty()) throw Error("train: run_dir is required");
  std::vector<std::string> files = configs;
  if (resume) {
    train::RunDir::check_resumable(run_dir);
    if (files.empty()) files.push_back(run_dir + "/config.yaml");
  }
  const Config config = resolve(files, overrides);
  train::TrainOptions options;
  options.run_dir = run_dir;
  options.resume = resume;
  options.show_progress = progress;
  options.stop_after_step = stop_after_step;
  SignalPoll signals;
  // Taking the GIL costs about a microsecond; polling once every 64 steps keeps it out of the
  // loop's profile.
  options.should_stop = [&signals, calls = uint64_t{0}]() mutable {
    return ++calls % 64 == 0 ? signals.poll() : signals.raised();
  };
  train::TrainResult result;
  {
    py::gil_scoped_release release;
    result = loop(config, options);
  }
  signals.rethrow();
  py::dict out;
  out["steps"] = result.steps;
  out["final_success"] = result.final_success;
  out["queries_spent"] = result.queries_spent;
  out["ratings"] = result.ratings;
  out["wall_s"] = result.wall_s;
  out["stopped"] = result.stopped;
  return out;
}

std::vector<std::string> keys_of(const ConfigSchema& schema) {
  std::vector<std::string> keys;
  for (const auto& k : schema.keys()) keys.push_back(k.key);
  return keys;
}

}  // namespace

void bind_train(py::module_& m) {
  m.def(
      "train",
      [](const std::vector<std::string>& configs, const std::vector<std::string>& overrides, const std::string& run_dir,
         bool resume, bool progress, int64_t stop_after_step) {
        if (configs.empty() && !resume)
          throw Error("train: config is required (a preset such as configs/drawer-open-quick.yaml), or resume=True");
        return run(train::resolve_train_config, train::run_training, configs, overrides, run_dir, resume, progress,
                   stop_after_step);
      },
      py::arg("configs"), py::arg("overrides"), py::arg("run_dir"), py::arg("resume"), py::arg("progress"),
      py::arg("stop_after_step") = 0);
  m.def("train_keys", [] { return keys_of(train::train_config_schema()); });

  m.def(
      "offline_train",
      [](const std::vector<std::string>& configs, const std::vector<std::string>& overrides, const std::string& run_dir,
         bool resume, bool progress, int64_t stop_after_step) {
        return run(offline::resolve_offline_config, offline::run_offline_training, configs, overrides, run_dir, resume,
                   progress, stop_after_step);
      },
      py::arg("configs"), py::arg("overrides"), py::arg("run_dir"), py::arg("resume"), py::arg("progress"),
      py::arg("stop_after_step") = 0);
  m.def("offline_train_keys", [] { return keys_of(offline::offline_train_config_schema()); });

  m.def(
      "offline_relabel",
      [](const std::string& data, const std::string& model, const std::string& out, const std::string& image_key,
         int threads, bool replace) {
        offline::RelabelSettings s;
        s.image_key = image_key;
        s.threads = threads;
        s.replace = replace;
        offline::RelabelSummary r;
        {
          py::gil_scoped_release release;
          r = offline::relabel_dataset(data, model, out, s);
        }
        py::dict d;
        d["demos"] = r.demos, d["frames"] = r.frames, d["seconds"] = r.seconds;
        d["min_reward"] = r.min_reward, d["mean_reward"] = r.mean_reward, d["max_reward"] = r.max_reward;
        return d;
      },
      py::arg("data"), py::arg("model"), py::arg("out"), py::arg("image_key"), py::arg("threads"), py::arg("replace"));

  m.def(
      "collect",
      [](const std::vector<std::string>& env_overrides, const std::string& out, int episodes, double noise,
         double partial, double failed, uint64_t seed) {
        offline::CollectSettings s;
        s.episodes = episodes, s.noise = noise, s.partial_fraction = partial, s.failed_fraction = failed, s.seed = seed;
        Config env = Config::resolve(env::env_config_schema(), {}, env_overrides);
        if (!env.is_set("init")) env.set("init", "random", "collect default");
        offline::CollectSummary summary;
        {
          py::gil_scoped_release release;
          summary = offline::summarize(offline::collect_to_file(env, s, out));
        }
        return summary.describe();
      },
      py::arg("env_overrides"), py::arg("out"), py::arg("episodes"), py::arg("noise"), py::arg("partial"),
      py::arg("failed"), py::arg("seed"));
}

}  // namespace erlvlm::python
