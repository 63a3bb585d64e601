// erlvlm offline rate | relabel | train: reward learning and RL from a demonstration dataset.
#include <cstdio>
#include <filesystem>
#include <memory>

#include "commands.h"
#include "stop_signals.h"
#include "erlvlm/core/error.h"
#include "erlvlm/data/demonstrations.h"
#include "erlvlm/offline/offline_train.h"
#include "erlvlm/offline/rate.h"
#include "erlvlm/offline/relabel.h"
#include "erlvlm/teacher/teacher.h"
#include "erlvlm/train/run_dir.h"
#include "teacher_flags.h"

namespace erlvlm::cli {
namespace fs = std::filesystem;

namespace {

struct RateArgs {
  TeacherFlags flags;
  std::string data, out;
  offline::RateSettings settings;
  bool force = false;
};

void run_rate(RateArgs& a) {
  Config config = a.flags.resolve();
  if (config.get_string("task_description").empty())
    throw Error("offline rate needs a task description: --task \"...\" (or task_description in the config)");
  auto teacher = teacher::make_teacher(config);  // a bad teacher setting fails here, before any output
  reward::DatasetInfo info;
  info.num_ratings = config.get_int("num_ratings");
  info.rating_labels = teacher::resolve_labels(config);
  info.task_description = config.get_string("task_description");
  data::ReadOptions read;
  read.obs_keys = {a.settings.image_key};
  read.sim_states = false;
  const data::Dataset dataset = data::read_hdf5(a.data, read);
  a.settings.show_progress = true;
  const offline::RateSummary s = offline::rate_dataset(dataset, a.data, *teacher, info, a.settings, a.out, a.force);
  print_teacher_summary(teacher->stats());
  std::string counts;
  for (size_t k = 0; k < s.class_counts.size(); ++k)
    counts += (counts.empty() ? "" : ", ") + info.rating_labels.at(k) + " " + std::to_string(s.class_counts[k]);
  std::printf("rated %lld of %lld frames (%lld from the answer store, %lld failed): %s; dataset in %s\n",
              static_cast<long long>(s.rated), static_cast<long long>(s.frames), static_cast<long long>(s.from_store),
              static_cast<long long>(s.failed), counts.c_str(), a.out.c_str());
}

void register_rate(CLI::App& offline_app) {
  auto args = std::make_shared<RateArgs>();
  auto* cmd = offline_app.add_subcommand("rate", "rate a demonstration dataset's frames with a teacher -> a rating dataset");
  cmd->add_option("--data", args->data, "demonstration dataset (robomimic HDF5)")->required();
  cmd->add_option("--out", args->out, "rating dataset folder to write (absent or empty)")->required();
  cmd->add_option("--task", args->flags.description, "task description (config task_description)");
  cmd->add_option("--image-key", args->settings.image_key, "obs/<key> with the frames")->capture_default_str();
  cmd->add_option("--every", args->settings.every, "rate every Nth step of each demo")->capture_default_str();
  cmd->add_option("--budget", args->settings.budget, "rate a uniform sample of this many frames instead (0: off)")
      ->capture_default_str();
  cmd->add_option("--seed", args->settings.seed, "seed of the --budget sample")->capture_default_str();
  cmd->add_option("--progress-goal", args->settings.progress_goal,
                  "synthetic teacher: the per-step progress of a finished task (default: the dataset's task's)");
  cmd->add_flag("--force", args->force, "replace a non-empty --out folder");
  args->flags.add_to(cmd);
  cmd->callback([args] { run_rate(*args); });
}

void register_relabel(CLI::App& offline_app) {
  auto args = std::make_shared<std::tuple<std::string, std::string, std::string, offline::RelabelSettings>>();
  auto& [data, model, out, settings] = *args;
  auto* cmd = offline_app.add_subcommand("relabel", "write a copy of a dataset with the learned reward of every frame");
  cmd->add_option("--data", data, "demonstration dataset (robomimic HDF5), read only")->required();
  cmd->add_option("--model", model, "reward model folder (erlvlm reward fit)")->required();
  cmd->add_option("--out", out, "the new dataset file")->required();
  cmd->add_option("--image-key", settings.image_key, "obs/<key> with the frames")->capture_default_str();
  cmd->add_option("--threads", settings.threads, "compute threads")->capture_default_str();
  cmd->add_flag("--force", settings.replace, "replace an existing --out file");
  cmd->callback([args] {
    auto& [data, model, out, settings] = *args;
    settings.show_progress = true;
    const offline::RelabelSummary s = offline::relabel_dataset(data, model, out, settings);
    std::printf("relabelled %lld frames of %lld demos in %.1f s (%.0f frames/s): learned reward min %.4g, mean %.4g, "
                "max %.4g; wrote %s\n",
                static_cast<long long>(s.frames), static_cast<long long>(s.demos), s.seconds,
                s.seconds > 0 ? s.frames / s.seconds : 0.0, s.min_reward, s.mean_reward, s.max_reward, out.c_str());
  });
}

struct TrainArgs {
  std::vector<std::string> configs, overrides;
  std::string data, run_dir, resume;
  bool quiet = false;
};

void run_train(const TrainArgs& a) {
  train::TrainOptions o;
  o.show_progress = !a.quiet;
  std::vector<std::string> overrides = a.overrides;
  if (!a.data.empty()) overrides.insert(overrides.begin(), "data=" + nlohmann::json(a.data).dump());
  std::vector<std::string> files = a.configs;
  if (!a.resume.empty()) {
    if (!a.run_dir.empty() && fs::path(a.run_dir) != fs::path(a.resume))
      throw Error("--resume names the run directory; do not also pass a different --run-dir");
    train::RunDir::check_resumable(a.resume);
    o.run_dir = a.resume;
    o.resume = true;
    if (files.empty()) files.push_back((fs::path(a.resume) / "config.yaml").string());
  } else {
    if (a.run_dir.empty()) throw Error("offline train needs --run-dir DIR (or --resume DIR)");
    train::RunDir::check_new(a.run_dir);
    o.run_dir = a.run_dir;
  }
  const Config config = offline::resolve_offline_config(files, overrides);
  o.should_stop = stop_on_signals();
  std::fprintf(stderr, "run directory: %s\n", o.run_dir.c_str());
  const train::TrainResult r = offline::run_offline_training(config, o);
  exit_if_stopped_by_signal(r, o.run_dir);  // a stopped run says so instead
  std::printf("trained %lld steps in %.0f s: final success rate %.2f; run in %s\n", static_cast<long long>(r.steps),
              r.wall_s, r.final_success, o.run_dir.c_str());
}

void register_train(CLI::App& offline_app) {
  auto args = std::make_shared<TrainArgs>();
  auto* cmd = offline_app.add_subcommand("train", "train IQL or BC on a demonstration dataset (offline RL)");
  cmd->add_option("--data", args->data, "demonstration dataset (config data)");
  cmd->add_option("--config", args->configs, "preset YAML file(s), e.g. configs/offline/drawer-open.yaml")
      ->allow_extra_args(false);
  cmd->add_option("--run-dir", args->run_dir, "run directory to create");
  cmd->add_option("--resume", args->resume, "continue the run in this directory from its last checkpoint");
  cmd->add_flag("--quiet", args->quiet, "no progress line");
  cmd->add_option("overrides", args->overrides, "key=value settings, e.g. algo=bc reward=sparse seed=2");
  cmd->footer("Settings (key=value):\n" + offline::offline_train_config_schema().describe());
  cmd->callback([args] { run_train(*args); });
}

}  // namespace

void register_offline_commands(CLI::App& app) {
  CLI::App* offline_app = app.add_subcommand("offline", "from demonstrations: rate their frames, relabel, train IQL/BC");
  offline_app->require_subcommand(1);
  register_rate(*offline_app);
  register_relabel(*offline_app);
  register_train(*offline_app);
}

}  // namespace erlvlm::cli
