#include "erlvlm/offline/rate.h"

#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <numeric>
#include <random>

#include "erlvlm/core/error.h"
#include "erlvlm/core/progress.h"
#include "erlvlm/core/system.h"
#include "erlvlm/env/env.h"
#include "erlvlm/offline/collect.h"

namespace erlvlm::offline {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

Image frame_of(const data::ImageArray& images, int64_t t) {
  Image img(images.width, images.height);
  const size_t bytes = img.pixels.size();
  std::copy_n(images.pixels.begin() + static_cast<ptrdiff_t>(t * bytes), bytes, img.pixels.begin());
  return img;
}

// The task's finished-progress value: the setting, else the dataset's task's, else 0.
double progress_goal_of(const data::Dataset& dataset, const RateSettings& s) {
  if (!std::isnan(s.progress_goal)) return s.progress_goal;
  const std::string task = task_of_env_args(dataset.env_args);
  return task.empty() ? 0 : env::task_progress_goal(task);
}

// The segment of one frame, with the ground truth the synthetic teacher rates from. Frame t shows
// the state before action t, whose progress and success step t - 1 recorded (the start: none yet).
teacher::Segment segment_of(const data::Demo& demo, const data::ImageArray& images, int64_t t, double goal) {
  teacher::Segment s;
  s.frames.push_back(frame_of(images, t));
  if (const auto p = demo.per_step.find(data::kProgressKey); p != demo.per_step.end()) {
    const auto& v = p->second.values;
    s.progress.push_back(t == 0 ? 0.0 : env::episode_progress(v[t - 1], v[0], goal));
  }
  if (const auto ok = demo.per_step.find(data::kSuccessKey); ok != demo.per_step.end())
    s.success.push_back(t > 0 && ok->second.values[t - 1] > 0.5f);
  return s;
}

void check_out_dir(const std::string& out_dir, bool replace) {
  if (out_dir.empty()) throw Error("offline rate needs --out DIR");
  if (!fs::exists(out_dir)) return;
  if (!fs::is_directory(out_dir)) throw Error(out_dir + ": exists and is not a folder");
  if (!fs::is_empty(out_dir) && !replace)
    throw Error(out_dir + ": not empty (give an absent or empty folder, or --force to replace it)");
}

}  // namespace

std::vector<std::pair<size_t, int64_t>> frames_to_rate(const data::Dataset& dataset, const RateSettings& s) {
  if (s.every < 1) throw Error("every must be >= 1, got " + std::to_string(s.every));
  if (s.budget < 0) throw Error("budget must be >= 0, got " + std::to_string(s.budget));
  std::vector<std::pair<size_t, int64_t>> all;
  for (size_t d = 0; d < dataset.demos.size(); ++d)
    for (int64_t t = 0; t < dataset.demos[d].steps(); t += s.budget > 0 ? 1 : s.every) all.emplace_back(d, t);
  if (s.budget <= 0 || s.budget >= static_cast<int64_t>(all.size())) return all;
  // A uniform sample without replacement, kept in dataset order.
  std::vector<size_t> order(all.size());
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 rng(s.seed);
  std::shuffle(order.begin(), order.end(), rng);
  order.resize(static_cast<size_t>(s.budget));
  std::sort(order.begin(), order.end());
  std::vector<std::pair<size_t, int64_t>> chosen;
  for (size_t i : order) chosen.push_back(all[i]);
  return chosen;
}

RateSummary rate_dataset(const data::Dataset& dataset, const std::string& origin, teacher::Teacher& teacher,
                         const reward::DatasetInfo& info, const RateSettings& s, const std::string& out_dir,
                         bool replace) {
  check_out_dir(out_dir, replace);
  for (const auto& d : dataset.demos)
    if (!d.image_obs.count(s.image_key))
      throw Error(origin + ": /data/" + d.name + "/obs/" + s.image_key + ": no such image key (--image-key)");
  const auto chosen = frames_to_rate(dataset, s);
  const double goal = progress_goal_of(dataset, s);

  const fs::path final_dir(out_dir);
  const fs::path work = final_dir.parent_path() / (final_dir.filename().string() + ".partial-" + std::to_string(getpid()));
  fs::remove_all(work);
  fs::create_directories(work / "images");
  RateSummary summary;
  summary.frames = static_cast<int64_t>(chosen.size());
  summary.class_counts.assign(static_cast<size_t>(info.num_ratings), 0);
  std::string lines;
  Progress progress("rate", summary.frames, s.show_progress);
  try {
    for (size_t first = 0; first < chosen.size(); first += static_cast<size_t>(std::max<int64_t>(1, s.batch))) {
      const size_t end = std::min(chosen.size(), first + static_cast<size_t>(std::max<int64_t>(1, s.batch)));
      std::vector<teacher::Segment> segments;
      for (size_t i = first; i < end; ++i) {
        const data::Demo& demo = dataset.demos[chosen[i].first];
        segments.push_back(segment_of(demo, demo.image_obs.at(s.image_key), chosen[i].second, goal));
      }
      const auto answers = teacher.rate(segments);
      for (size_t i = first; i < end; ++i) {
        const teacher::RatingAnswer& a = answers[i - first];
        if (!a.ok()) {
          ++summary.failed;
          ++summary.failures[teacher::failure_name(a.failure)];
          continue;
        }
        const auto& [d, t] = chosen[i];
        char name[96];
        std::snprintf(name, sizeof name, "images/%s_%06lld.png", dataset.demos[d].name.c_str(), static_cast<long long>(t));
        save_png((work / name).string(), segments[i - first].frames[0]);
        ++summary.rated;
        summary.from_store += a.cached;
        ++summary.class_counts.at(static_cast<size_t>(*a.rating));
        lines += json{{"frames", {name}}, {"rating", *a.rating}, {"teacher", teacher.name()},
                      {"demo", dataset.demos[d].name}, {"step", t}}
                     .dump() + "\n";
      }
      progress.update(static_cast<int64_t>(end));
    }
    progress.finish();
    write_file_atomic((work / "ratings.jsonl").string(), lines);
    reward::write_dataset_info(work.string(), info);
    if (fs::exists(final_dir)) fs::remove_all(final_dir);
    fs::rename(work, final_dir);
  } catch (...) {
    std::error_code ignored;
    fs::remove_all(work, ignored);
    throw;
  }
  return summary;
}

}  // namespace erlvlm::offline
