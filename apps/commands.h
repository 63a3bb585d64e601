#pragma once
// Each module's sub-commands register themselves on the top-level CLI here. A command's
// callback throws erlvlm::Error for bad input; main() prints it as one line and exits 2.
#include <CLI/CLI.hpp>

namespace erlvlm::cli {

void register_reward_commands(CLI::App& app);  // cmd_reward.cc: reward fit / reward predict
void register_env_commands(CLI::App& app);     // cmd_env.cc: env list / rollout / render
void register_teacher_commands(CLI::App& app);  // cmd_teacher.cc: rate / consistency / export-ratings
void register_train_commands(CLI::App& app);    // cmd_train.cc: train / eval / report
void register_offline_commands(CLI::App& app);  // cmd_offline.cc: offline rate / relabel / train
void register_sweep_commands(CLI::App& app);    // cmd_sweep.cc: sweep / sweep status

}  // namespace erlvlm::cli
