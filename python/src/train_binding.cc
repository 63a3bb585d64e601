// erlvlm::train as _erlvlm.train: the CLI's loop in-process, without the GIL, stopped cleanly by
// Ctrl-C (TrainOptions::should_stop, polled between steps: the loop saves a checkpoint and
// returns, then KeyboardInterrupt is raised here).
#include <type_traits>
#include <utility>

#include "common.h"
#include "erlvlm/core/error.h"
#include "erlvlm/train/run_dir.h"
#include "erlvlm/train/train.h"

namespace erlvlm::python {
namespace {

// TrainOptions::should_stop and TrainResult::stopped are new to train.h; until a build has
// them the binding runs without them (Ctrl-C then waits for the run's end).
template <typename T, typename = void>
struct HasShouldStop : std::false_type {};
template <typename T>
struct HasShouldStop<T, std::void_t<decltype(std::declval<T&>().should_stop)>> : std::true_type {};
template <typename T, typename = void>
struct HasStopped : std::false_type {};
template <typename T>
struct HasStopped<T, std::void_t<decltype(std::declval<T&>().stopped)>> : std::true_type {};

template <typename Options>
void poll_signals(Options& options, SignalPoll& signals) {
  if constexpr (HasShouldStop<Options>::value) {
    // Taking the GIL costs about a microsecond; polling once every 64 steps keeps it out of
    // the loop's profile.
    options.should_stop = [&signals, calls = uint64_t{0}]() mutable {
      return ++calls % 64 == 0 ? signals.poll() : signals.raised();
    };
  } else {
    (void)options, (void)signals;
  }
}

template <typename Result>
bool stopped(const Result& r) {
  if constexpr (HasStopped<Result>::value) return r.stopped;
  else return ((void)r, false);
}

py::dict run(const std::vector<std::string>& configs, const std::vector<std::string>& overrides,
             const std::string& run_dir, bool resume, bool progress, int64_t stop_after_step) {
  if (run_dir.empty()) throw Error("train: run_dir is required");
  std::vector<std::string> files = configs;
  // As `erlvlm train --resume DIR`: the run's own config.yaml unless configs are given.
  if (resume) {
    train::RunDir::check_resumable(run_dir);
    if (files.empty()) files.push_back(run_dir + "/config.yaml");
  } else if (files.empty()) {
    throw Error("train: config is required (a preset such as configs/drawer-open-quick.yaml), or resume=True");
  }
  const Config config = train::resolve_train_config(files, overrides);
  train::TrainOptions options;
  options.run_dir = run_dir;
  options.resume = resume;
  options.show_progress = progress;
  options.stop_after_step = stop_after_step;
  SignalPoll signals;
  poll_signals(options, signals);
  train::TrainResult result;
  {
    py::gil_scoped_release release;
    result = train::run_training(config, options);
  }
  signals.rethrow();
  py::dict out;
  out["steps"] = result.steps;
  out["final_success"] = result.final_success;
  out["queries_spent"] = result.queries_spent;
  out["ratings"] = result.ratings;
  out["wall_s"] = result.wall_s;
  out["stopped"] = stopped(result);
  return out;
}

}  // namespace

void bind_train(py::module_& m) {
  m.def("train", &run, py::arg("configs"), py::arg("overrides"), py::arg("run_dir"), py::arg("resume"),
        py::arg("progress"), py::arg("stop_after_step") = 0);
  m.attr("TRAIN_STOPS_ON_SIGNAL") = HasShouldStop<train::TrainOptions>::value;
  m.def("train_keys", [] {
    std::vector<std::string> keys;
    for (const auto& k : train::train_config_schema().keys()) keys.push_back(k.key);
    return keys;
  });
}

}  // namespace erlvlm::python
