#pragma once
// A training command stops cleanly on SIGTERM (Slurm's preemption and scancel, kill) and SIGUSR1
// (the sweep's sbatch script, warned of its time limit): the loop finishes its episode, saves a
// checkpoint and returns, so `train --resume` loses no step.
#include <functional>
#include <string>

#include "erlvlm/train/train.h"

namespace erlvlm::cli {

// Installs the handlers and returns the TrainOptions::should_stop that reads them.
std::function<bool()> stop_on_signals();
// After a run that a signal stopped: says where it stopped and exits with 128 + the signal, the
// status of a killed process, so that a sweep or Slurm counts it as interrupted, not finished.
void exit_if_stopped_by_signal(const train::TrainResult& result, const std::string& run_dir);

}  // namespace erlvlm::cli
