// Teacher commands: rate, consistency, export-ratings. Thin: parse, build the config, call the
// library, print.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>

#include "commands.h"
#include "teacher_flags.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/progress.h"
#include "erlvlm/env/rollout.h"
#include "erlvlm/teacher/consistency.h"
#include "erlvlm/teacher/store.h"
#include "erlvlm/teacher/teacher.h"

namespace erlvlm::cli {

void register_teacher_commands(CLI::App& app) {
  {
    auto flags = std::make_shared<TeacherFlags>();
    auto images = std::make_shared<std::vector<std::string>>();
    auto* cmd = app.add_subcommand("rate", "rate images with a teacher; one JSON line per image");
    flags->add_to(cmd);
    cmd->add_option("--task", flags->description, "task description (config task_description)");
    cmd->add_option("images", *images, "image files (PNG, JPEG)")->required();
    cmd->callback([flags, images] {
      Config config = flags->resolve();
      if (config.get_string("task_description").empty())
        throw Error("rate needs a task description: --task \"...\" (or task_description in the config)");
      auto t = teacher::make_teacher(config);  // a missing key or bad setting fails here, first
      std::vector<teacher::Segment> segments;
      for (const auto& path : *images) segments.push_back({{load_image(path)}, {}, {}, {}, {}});
      Progress progress("rate", static_cast<int64_t>(segments.size()), segments.size() > 1);
      t->set_progress([&](size_t done, size_t) { progress.update(static_cast<int64_t>(done)); });
      auto answers = t->rate(segments);
      int failed = 0;
      for (size_t i = 0; i < answers.size(); ++i) {
        const auto& a = answers[i];
        nlohmann::json j = {{"image", (*images)[i]}, {"rating", nullptr}, {"label", nullptr},
                            {"analysis", a.analysis()}, {"cached", a.cached}};
        if (a.ok()) {
          j["rating"] = *a.rating;
          j["label"] = a.label;
        } else {
          ++failed;
          j["error"] = std::string(teacher::failure_name(a.failure)) + ": " + a.error;
        }
        std::cout << j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) << "\n";
      }
      progress.finish(std::to_string(answers.size() - failed) + " rated, " + std::to_string(failed) + " failed");
      std::cout.flush();
      print_teacher_summary(t->stats());
      if (failed) throw CLI::RuntimeError(1);
    });
  }
  {
    auto flags = std::make_shared<TeacherFlags>();
    auto opt = std::make_shared<std::tuple<std::string, std::string, std::string, int, int, int, bool>>(
        "", "", "consistency", 0, 1, 10, false);
    auto* cmd = app.add_subcommand(
        "consistency", "rate an expert trajectory repeatedly: per-step agreement and accuracy (appendix F)");
    flags->add_to(cmd);
    cmd->add_option("--task", std::get<0>(*opt), "env task whose expert is recorded and rated (also the report title)");
    cmd->add_option("--description", flags->description, "task description (config task_description)");
    cmd->add_option("--recording", std::get<1>(*opt), "an env rollout recording (index.jsonl + frames)");
    cmd->add_option("--out", std::get<2>(*opt), "report folder")->capture_default_str();
    cmd->add_option("--episode", std::get<3>(*opt), "episode of the recording")->capture_default_str();
    cmd->add_option("--stride", std::get<4>(*opt), "rate every k-th step")->capture_default_str();
    cmd->add_option("--trials", std::get<5>(*opt), "repeated trials")->capture_default_str();
    cmd->add_flag("--use-cache", std::get<6>(*opt),
                  "answer from the store (off: each trial asks again; the answers are stored all the same)");
    auto calibrate = std::make_shared<double>(0);
    cmd->add_option("--calibrate", *calibrate,
                    "synthetic teacher: also print the teacher.noise at which the accuracy on this "
                    "trajectory is this value (e.g. the paper's 0.65)");
    cmd->callback([flags, opt, calibrate] {
      auto& [task, recording, out, episode, stride, trials, use_cache] = *opt;
      if (trials < 1) throw Error("--trials must be at least 1");
      if (recording.empty()) {
        // Run the task's scripted expert once and record it (the paper's setting).
        if (task.empty()) throw Error("consistency needs --task TASK (runs the expert) or --recording DIR");
        Config env_config = Config::resolve(env::env_config_schema(), {}, {"task=" + task});
        auto environment = env::make_env(env_config);
        env::RolloutOptions rollout;
        rollout.episodes = 1;
        rollout.record_dir = (std::filesystem::path(out) / "expert_recording").string();
        std::filesystem::remove_all(rollout.record_dir);
        env::run_rollouts(*environment, rollout);
        recording = rollout.record_dir;
      }
      Config config = flags->resolve();
      if (!use_cache) config.set("teacher.cache_read", "false", "consistency (each trial asks again)");
      if (config.get_string("task_description").empty() && config.get_string("teacher.kind") != "synthetic")
        throw Error("consistency needs a task description: --description \"...\" (or task_description)");
      auto traj = teacher::load_recording(recording, episode, stride);
      auto t = teacher::make_teacher(config);
      Progress progress("consistency", static_cast<int64_t>(traj.frames.size()) * trials);
      int64_t base = 0;
      t->set_progress([&](size_t done, size_t total) {
        progress.update(base + static_cast<int64_t>(done));
        if (done == total) base += static_cast<int64_t>(total);
      });
      auto result = teacher::check_consistency(*t, traj, trials);
      progress.finish();
      std::string title = (task.empty() ? std::filesystem::path(recording).filename().string() : task) + " | " + t->name() + " | n=" +
                          std::to_string(t->num_ratings());
      teacher::write_consistency_report(result, t->labels(), title, out);
      auto num = [](double v) { return std::isnan(v) ? nlohmann::json(nullptr) : nlohmann::json(v); };
      nlohmann::json j = {{"steps", result.success.size()}, {"trials", trials},
                          {"mean_agreement", result.mean_agreement}, {"accuracy_mean", num(result.accuracy_mean)},
                          {"accuracy_std", num(result.accuracy_std)},
                          {"step_accuracy_mean", num(result.step_accuracy_mean)},
                          {"step_accuracy_std", num(result.step_accuracy_std)}, {"failures", result.failures},
                          {"picture", out + "/consistency.png"}, {"report", out + "/consistency.json"}};
      if (*calibrate > 0) j["calibrated_noise"] = teacher::calibrate_noise(traj, config, *calibrate, trials);
      std::cout << j.dump() << std::endl;
      print_teacher_summary(t->stats());
    });
  }
  {
    auto args = std::make_shared<std::tuple<std::string, std::string, std::string, bool, int>>("", "", "", false, 0);
    auto* cmd = app.add_subcommand("export-ratings", "write a teacher answer store as a rating dataset");
    cmd->add_option("--store", std::get<0>(*args), "answer store folder (teacher.cache_dir)")->required();
    cmd->add_option("--out", std::get<1>(*args), "rating dataset folder to write")->required();
    cmd->add_option("--task", std::get<2>(*args), "only entries of this task description");
    cmd->add_flag("--overwrite", std::get<3>(*args), "replace an existing ratings.jsonl");
    cmd->add_option("--frames", std::get<4>(*args), "only segments of this many frames (a dataset has one length)");
    cmd->callback([args] {
      teacher::ExportOptions o;
      o.task = std::get<2>(*args);
      o.overwrite = std::get<3>(*args);
      o.frames = std::get<4>(*args);
      auto s = teacher::export_dataset(std::get<0>(*args), std::get<1>(*args), o);
      std::cout << nlohmann::json({{"entries", s.entries}, {"ratings", s.ratings}, {"skipped", s.skipped}}).dump()
                << std::endl;
    });
  }
}

}  // namespace erlvlm::cli
