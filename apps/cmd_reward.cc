// erlvlm reward fit | predict | example
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>

#include "commands.h"
#include "erlvlm/core/config.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/image.h"
#include "erlvlm/core/progress.h"
#include "erlvlm/core/system.h"
#include "erlvlm/reward/dataset.h"
#include "erlvlm/reward/ensemble.h"
#include "erlvlm/reward/example_dataset.h"
#include "erlvlm/reward/model_dir.h"
#include "erlvlm/reward/rating_model.h"
#include "erlvlm/reward/trainer.h"

namespace erlvlm::cli {
namespace fs = std::filesystem;
using namespace erlvlm::reward;

namespace {

struct FitArgs {
  std::string data, out;
  std::vector<std::string> configs, overrides;
  bool force = false, quiet = false, allow_outside_paths = false;
};

void print_summary(const RatingDataset& data, const FitSummary& summary) {
  const auto& last = summary.last();
  std::printf("fit: %zu passes%s, final loss %.4f, training accuracy %.3f\n", summary.passes.size(),
              summary.stopped_early ? " (stopped early)" : "", last.loss, last.accuracy);
  std::printf("%-4s %-16s %8s %10s\n", "id", "rating", "count", "accuracy");
  for (int64_t c = 0; c < data.info.num_ratings; ++c) {
    double acc = last.class_accuracy[c];
    std::printf("%-4lld %-16s %8lld %10s\n", static_cast<long long>(c), data.info.rating_labels[c].c_str(),
                static_cast<long long>(last.class_counts[c]),
                std::isnan(acc) ? "-" : std::to_string(acc).substr(0, 5).c_str());
  }
}

void run_fit(const FitArgs& a) {
  Config config = Config::resolve(reward_config_schema(), a.configs, a.overrides);
  FitSettings settings = fit_settings_from(config);
  NetSpec spec = net_spec_from(config);
  const fs::path out = check_model_dir(a.out, a.force, "--out " + a.out, "choose another --out or pass --force", a.data);
  const int threads = compute_threads_from(config);
  compute::set_compute_threads(threads);

  DatasetLoadOptions load;
  load.allow_outside_paths = a.allow_outside_paths;
  RatingDataset data = load_rating_dataset(a.data, load);
  RatedSegments segments;
  segments.labels = data.labels();
  segments.num_classes = data.info.num_ratings;
  if (spec.kind == NetKind::Cnn) {
    std::fprintf(stderr, "loading %zu segments x %lld frames at %lldx%lld\n", data.entries.size(),
                 static_cast<long long>(data.segment_length), static_cast<long long>(spec.image_size),
                 static_cast<long long>(spec.image_size));
    segments.frames = load_frames(data, spec.image_size, threads);
  } else {
    segments.frames = load_inputs(data);
    spec.input_dim = segments.frames.size(2);
  }

  RewardEnsemble ensemble(spec, settings.seed);
  RewardTrainer trainer(ensemble, settings);
  Progress progress("reward fit", settings.max_passes, !a.quiet);
  auto summary = trainer.fit(segments, [&](int64_t pass, const PassStats& s) {
    char status[96];
    std::snprintf(status, sizeof status, "loss %.4f acc %.3f", s.loss, s.accuracy);
    progress.update(pass + 1, status);
  });
  progress.finish();

  nlohmann::json summary_json{{"passes", summary.passes.size()},
                              {"stopped_early", summary.stopped_early},
                              {"loss", summary.last().loss},
                              {"accuracy", summary.last().accuracy},
                              {"class_counts", summary.last().class_counts},
                              {"dataset", fs::absolute(a.data).string()},
                              {"num_ratings", data.info.num_ratings},
                              {"rating_labels", data.info.rating_labels}};
  std::vector<double> class_acc;
  for (double v : summary.last().class_accuracy) class_acc.push_back(std::isnan(v) ? -1.0 : v);
  summary_json["class_accuracy"] = class_acc;
  write_model_dir(out, [&](const fs::path& scratch) {
    ensemble.save(scratch.string());
    config.save((scratch / "config.yaml").string());
    write_file_atomic((scratch / "fit_summary.json").string(), summary_json.dump(2) + "\n");
  });
  print_summary(data, summary);
  std::printf("model written to %s\n", out.c_str());
}

struct PredictArgs {
  std::string model, data;
  std::vector<std::string> images;
  int threads = 2;
  bool allow_outside_paths = false;
};

void run_predict(const PredictArgs& a) {
  if (a.data.empty() == a.images.empty()) throw Error("reward predict needs either --data DIR or IMAGE paths");
  if (a.threads < 0 || a.threads > kMaxThreads)
    throw Error("--threads must be in 0.." + std::to_string(kMaxThreads) + " (0 = all cores), got " + std::to_string(a.threads));
  compute::set_compute_threads(a.threads);
  RewardEnsemble ensemble = RewardEnsemble::load(a.model);
  if (ensemble.spec().kind != NetKind::Cnn) throw Error(a.model + ": predict takes images; this model is a state-action MLP");
  const int64_t size = ensemble.spec().image_size;
  std::vector<std::string> names, paths;
  if (!a.data.empty()) {
    DatasetLoadOptions load;
    load.require_two_classes = false;
    load.allow_outside_paths = a.allow_outside_paths;
    RatingDataset data = load_rating_dataset(a.data, load);
    for (const auto& e : data.entries)
      for (const auto& f : e.frames) names.push_back(f), paths.push_back((fs::path(a.data) / f).string());
  } else {
    names = paths = a.images;
  }
  // Decode in chunks so a large folder never sits in memory as float.
  std::printf("image");
  for (int64_t m = 0; m < ensemble.size(); ++m) std::printf(",member_%lld", static_cast<long long>(m));
  std::printf(",mean\n");
  const size_t chunk = 256;
  for (size_t start = 0; start < paths.size(); start += chunk) {
    size_t end = std::min(paths.size(), start + chunk);
    auto frames = torch::empty({static_cast<int64_t>(end - start), 3, size, size}, torch::kUInt8);
    for (size_t i = start; i < end; ++i) {
      Image img = resize_image(load_image(paths[i]), static_cast<int>(size), static_cast<int>(size));
      auto hwc = torch::from_blob(img.pixels.data(), {size, size, 3}, torch::kUInt8);
      frames[static_cast<int64_t>(i - start)].copy_(hwc.permute({2, 0, 1}));
    }
    auto rewards = ensemble.all_member_rewards(frames);
    auto mean = rewards.mean(0);
    for (size_t i = start; i < end; ++i) {
      std::printf("%s", names[i].c_str());
      for (int64_t m = 0; m < ensemble.size(); ++m)
        std::printf(",%.6f", rewards[m][static_cast<int64_t>(i - start)].item<double>());
      std::printf(",%.6f\n", mean[static_cast<int64_t>(i - start)].item<double>());
    }
  }
}

}  // namespace

void register_reward_commands(CLI::App& app) {
  auto* reward = app.add_subcommand("reward", "fit reward models to ratings, and use them");
  reward->require_subcommand(1);

  auto fit_args = std::make_shared<FitArgs>();
  auto* fit = reward->add_subcommand("fit", "fit a reward ensemble to a rating dataset");
  fit->add_option("--data", fit_args->data, "rating dataset folder (dataset.yaml + ratings.jsonl)")->required();
  fit->add_option("--out", fit_args->out, "model directory to write (only when the fit succeeds)")->required();
  fit->add_option("--config", fit_args->configs, "YAML config file(s), applied in order")->allow_extra_args(false);
  fit->add_flag("--force", fit_args->force, "replace an existing model in --out");
  fit->add_flag("--quiet", fit_args->quiet, "no progress line");
  fit->add_flag("--allow-outside-paths", fit_args->allow_outside_paths,
                "read frames named by absolute paths or paths leaving the dataset folder");
  fit->add_option("overrides", fit_args->overrides, "key=value settings, e.g. reward_loss=ce");
  fit->footer("Settings (key=value):\n" + reward_config_schema().describe());
  fit->callback([fit_args] { run_fit(*fit_args); });

  auto predict_args = std::make_shared<PredictArgs>();
  auto* predict = reward->add_subcommand("predict", "print each image's reward (CSV: image, members, mean)");
  predict->add_option("--model", predict_args->model, "model directory written by reward fit")->required();
  predict->add_option("--data", predict_args->data, "a rating dataset folder: predict all its frames");
  predict->add_option("--threads", predict_args->threads, "compute threads");
  predict->add_flag("--allow-outside-paths", predict_args->allow_outside_paths,
                    "read frames named by absolute paths or paths leaving the dataset folder");
  predict->add_option("images", predict_args->images, "image files (PNG/JPEG)");
  predict->callback([predict_args] { run_predict(*predict_args); });

  auto example = std::make_shared<std::pair<std::string, ExampleDatasetOptions>>();
  auto* ex = reward->add_subcommand("example", "write a small rating dataset whose true value is known");
  ex->add_option("--out", example->first, "folder to write")->required();
  ex->add_option("--count", example->second.count, "number of rated images");
  ex->add_option("--image-size", example->second.image_size, "image width and height");
  ex->add_option("--num-ratings", example->second.num_ratings, "rating levels n");
  ex->add_option("--noise", example->second.noise, "fraction of wrong labels");
  ex->add_option("--seed", example->second.seed, "seed");
  ex->callback([example] {
    auto items = write_example_dataset(example->first, example->second);
    std::printf("wrote %zu rated images to %s\n", items.size(), example->first.c_str());
  });
}

}  // namespace erlvlm::cli
