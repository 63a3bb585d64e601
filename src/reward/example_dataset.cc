#include "erlvlm/reward/example_dataset.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>

#include "erlvlm/core/error.h"
#include "erlvlm/core/image.h"
#include "erlvlm/core/system.h"
#include "erlvlm/reward/dataset.h"

namespace erlvlm::reward {
namespace fs = std::filesystem;

namespace {
Image draw_scene(int64_t size, double x, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(0, 1);
  Image img(static_cast<int>(size), static_cast<int>(size));
  const int s = static_cast<int>(size);
  const int shade = 150 + static_cast<int>(40 * u(rng));  // lighting varies per image
  for (int y = 0; y < s; ++y)
    for (int px = 0; px < s; ++px) {
      uint8_t* p = img.at(px, y);
      int grain = static_cast<int>(12 * u(rng));
      p[0] = static_cast<uint8_t>(shade + grain);
      p[1] = static_cast<uint8_t>(shade - 10 + grain);
      p[2] = static_cast<uint8_t>(shade - 30 + grain);
    }
  const int cube = std::max(4, s / 8);
  // Goal: a dark square at the right edge, at mid height.
  const int goal_y = s / 2 - cube / 2;
  for (int y = goal_y - 1; y < goal_y + cube + 1; ++y)
    for (int px = s - cube - 2; px < s; ++px) {
      uint8_t* p = img.at(px, y);
      p[0] = p[1] = p[2] = 30;
    }
  // Cube: its left edge moves from 0 to the goal's left edge; height jitters.
  const int cx = static_cast<int>(std::lround(x * (s - cube - 2)));
  const int cy = std::clamp(goal_y + static_cast<int>((u(rng) - 0.5) * s / 3), 0, s - cube);
  for (int y = cy; y < cy + cube; ++y)
    for (int px = cx; px < std::min(s, cx + cube); ++px) {
      uint8_t* p = img.at(px, y);
      p[0] = 200, p[1] = 30, p[2] = 30;
    }
  return img;
}
}  // namespace

std::vector<ExampleItem> write_example_dataset(const std::string& dir,
                                               const ExampleDatasetOptions& o) {
  if (o.count < 2) throw Error("the example dataset needs at least 2 images");
  if (o.num_ratings < 2 || o.num_ratings > kMaxNumRatings)
    throw Error("num_ratings must be in 2.." + std::to_string(kMaxNumRatings));
  if (o.noise < 0 || o.noise > 1) throw Error("noise must be in [0, 1]");
  fs::create_directories(fs::path(dir) / "images");
  std::mt19937_64 rng(o.seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<ExampleItem> items;
  std::string jsonl, truth = "frame,value,true_rating,rating\n";
  for (int64_t i = 0; i < o.count; ++i) {
    ExampleItem it;
    it.value = u(rng);
    it.true_rating = std::min<int64_t>(o.num_ratings - 1,
                                       static_cast<int64_t>(o.num_ratings * it.value * it.value));
    it.rating = it.true_rating;
    if (u(rng) < o.noise) {  // a wrong label: any other class, uniformly
      int64_t shift = 1 + static_cast<int64_t>(u(rng) * (o.num_ratings - 1));
      it.rating = (it.true_rating + std::min(shift, o.num_ratings - 1)) % o.num_ratings;
    }
    char name[32];
    std::snprintf(name, sizeof name, "images/%06lld.png", static_cast<long long>(i));
    it.frame = name;
    save_png((fs::path(dir) / it.frame).string(), draw_scene(o.image_size, it.value, rng));
    nlohmann::json j{{"frames", {it.frame}}, {"rating", it.rating}, {"teacher", "synthetic:example"}};
    jsonl += j.dump() + "\n";
    truth += it.frame + "," + std::to_string(it.value) + "," + std::to_string(it.true_rating) + "," +
             std::to_string(it.rating) + "\n";
    items.push_back(it);
  }
  DatasetInfo info;
  info.num_ratings = o.num_ratings;
  static const std::vector<std::string> three{"Bad", "Average", "Good"};
  for (int64_t c = 0; c < o.num_ratings; ++c)
    info.rating_labels.push_back(o.num_ratings == 3 ? three[c] : "level " + std::to_string(c));
  info.task_description = "push the red cube into the dark goal on the right";
  write_dataset_info(dir, info);
  write_file_atomic((fs::path(dir) / "ratings.jsonl").string(), jsonl);
  write_file_atomic((fs::path(dir) / "truth.csv").string(), truth);
  return items;
}

}  // namespace erlvlm::reward
