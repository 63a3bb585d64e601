// erlvlm env list | rollout | render | collect: the MetaWorld environments from the command line.
#include <cstdio>
#include <filesystem>
#include <memory>

#include "commands.h"
#include "erlvlm/core/config.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/progress.h"
#include "erlvlm/env/env.h"
#include "erlvlm/env/rollout.h"
#include "erlvlm/offline/collect.h"

namespace erlvlm::cli {
namespace {

// Env options shared by the sub-commands: --task, config files and key=value overrides.
struct EnvArgs {
  std::string task;
  std::vector<std::string> config_files;
  std::vector<std::string> overrides;

  void add_to(CLI::App* command) {
    command->add_option("--task", task, "task: sweep-into, drawer-open or soccer (-v2 accepted)")->required();
    command->add_option("-c,--config", config_files, "YAML files with env keys, applied in order")->allow_extra_args(false);
    command->add_option("overrides", overrides, "env key=value overrides:\n" + env::env_config_schema().describe());
  }

  Config config() const {
    std::vector<std::string> all = overrides;
    all.insert(all.begin(), "task=" + task);
    return Config::resolve(env::env_config_schema(), config_files, all);
  }
  std::unique_ptr<env::Env> make() const { return env::make_env(config()); }
};

void register_list(CLI::App& env_app) {
  CLI::App* list = env_app.add_subcommand("list", "list the tasks and the env config keys");
  list->callback([] {
    for (const std::string& name : env::task_names())
      std::printf("%-12s MetaWorld %s-v2, camera %s-v2\n", name.c_str(), name.c_str(), name.c_str());
    std::printf("\nconfig keys:\n%s", env::env_config_schema().describe().c_str());
  });
}

void register_rollout(CLI::App& env_app) {
  auto args = std::make_shared<EnvArgs>();
  auto options = std::make_shared<env::RolloutOptions>();
  auto policy = std::make_shared<std::string>("expert");
  CLI::App* rollout = env_app.add_subcommand("rollout", "run episodes with the scripted expert or a random policy");
  args->add_to(rollout);
  rollout->add_option("--policy", *policy, "expert or random")->capture_default_str();
  rollout->add_option("--episodes", options->episodes, "number of episodes")->capture_default_str();
  rollout->add_option("--seed", options->seed, "seed of episode 0 (episode i uses seed + i)")->capture_default_str();
  rollout->add_option("--record", options->record_dir, "write frames, index.jsonl and episodes.jsonl here");
  rollout->callback([args, options, policy] {
    options->policy = env::parse_policy(*policy);
    options->show_progress = true;
    auto env = args->make();
    const env::RolloutSummary summary = env::run_rollouts(*env, *options);
    for (size_t i = 0; i < summary.episodes.size(); ++i) {
      const env::EpisodeSummary& e = summary.episodes[i];
      std::printf("episode %zu: return %.1f, success %s (first at step %d), final progress %.4f\n", i,
                  e.episode_return, e.success ? "yes" : "no", e.first_success, e.final_progress);
    }
    std::printf("%s %s: success rate %.2f over %zu episodes, mean return %.1f\n", env->task().c_str(),
                policy->c_str(), summary.success_rate(), summary.episodes.size(), summary.mean_return());
  });
}

void register_render(CLI::App& env_app) {
  auto args = std::make_shared<EnvArgs>();
  auto out = std::make_shared<std::string>();
  auto steps = std::make_shared<int>(0);
  auto seed = std::make_shared<uint64_t>(0);
  CLI::App* render = env_app.add_subcommand("render", "render the task's camera view to a PNG file");
  args->add_to(render);
  render->add_option("--out", *out, "output PNG file")->required();
  render->add_option("--steps", *steps, "expert steps to take before rendering")->capture_default_str();
  render->add_option("--seed", *seed, "reset seed")->capture_default_str();
  render->callback([args, out, steps, seed] {
    auto env = args->make();
    std::vector<double> obs = env->reset(*seed);
    for (int i = 0; i < *steps && i < env->max_episode_steps(); ++i) obs = env->step(env->expert_action(obs)).observation;
    save_png(*out, env->render());
    std::printf("wrote %s\n", out->c_str());
  });
}

void register_collect(CLI::App& env_app) {
  auto args = std::make_shared<EnvArgs>();
  auto settings = std::make_shared<offline::CollectSettings>();
  auto out = std::make_shared<std::string>();
  CLI::App* collect = env_app.add_subcommand(
      "collect", "write imperfect demonstrations (noisy expert, pauses, partial and failed episodes) to robomimic HDF5");
  args->add_to(collect);
  collect->add_option("--out", *out, "HDF5 file to write (its folder must exist)")->required();
  collect->add_option("--episodes", settings->episodes, "number of demonstrations")->capture_default_str();
  collect->add_option("--policy", settings->policy, "expert (the mix of kinds) or random")->capture_default_str();
  collect->add_option("--noise", settings->noise, "sigma of the Gaussian action noise")->capture_default_str();
  collect->add_option("--partial", settings->partial_fraction, "fraction of partial episodes (the expert stops partway)")
      ->capture_default_str();
  collect->add_option("--failed", settings->failed_fraction, "fraction of failed episodes (random or heavily noised)")
      ->capture_default_str();
  collect->add_option("--failed-noise", settings->failed_noise, "sigma of a failed episode's noised expert")
      ->capture_default_str();
  collect->add_option("--pause-probability", settings->pause_probability, "chance per step that the operator holds still")
      ->capture_default_str();
  collect->add_option("--pause-max-steps", settings->pause_max_steps, "longest pause in steps")->capture_default_str();
  collect->add_option("--steps-after-success", settings->steps_after_success, "steps recorded after the first success")
      ->capture_default_str();
  collect->add_option("--seed", settings->seed, "seed of everything (episode i's start, noise, kinds)")->capture_default_str();
  collect->footer("init defaults to random here, so that demonstrations start in different states.\n");
  collect->callback([args, settings, out] {
    Config config = args->config();
    if (!config.is_set("init")) config.set("init", "random", "env collect default");
    offline::check_settings(*settings);
    Progress bar("collect", settings->episodes);
    int steps = 0;
    const data::Dataset dataset = offline::collect_to_file(config, *settings, *out, [&](int done, const data::Demo& d) {
      steps += static_cast<int>(d.steps());
      bar.update(done, std::to_string(steps) + " steps");
    });
    bar.finish();
    std::error_code ec;
    const auto bytes = std::filesystem::file_size(*out, ec);
    std::printf("%s\nwrote %s (%.1f MB)\n", offline::summarize(dataset).describe().c_str(), out->c_str(),
                ec ? 0.0 : bytes / 1e6);
  });
}

}  // namespace

void register_env_commands(CLI::App& app) {
  CLI::App* env_app = app.add_subcommand("env", "MetaWorld environments: list, rollout, render, collect");
  env_app->require_subcommand(1);
  register_list(*env_app);
  register_rollout(*env_app);
  register_render(*env_app);
  register_collect(*env_app);
}

}  // namespace erlvlm::cli
