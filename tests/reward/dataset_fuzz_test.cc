// Deterministic fuzzing of rating datasets: random mutations of valid ratings.jsonl lines; each
// dataset must load (and its frames decode) or throw erlvlm::Error, never crash or throw
// anything else.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "../core/fuzz_mutator.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/image.h"
#include "erlvlm/reward/dataset.h"
#include "test_util.h"

namespace erlvlm::reward {
namespace {

TEST(DatasetFuzz, MutatedLinesLoadOrThrowError) {
  auto dir = erlvlm::testing::scratch_dir("ds_fuzz");
  std::filesystem::create_directories(dir + "/images");
  for (int i = 0; i < 2; ++i) save_png(dir + "/images/" + std::to_string(i) + ".png", Image(6, 5));
  std::ofstream(dir + "/dataset.yaml") << "num_ratings: 3\nrating_labels: [Bad, Average, Good]\n";
  const std::string first = "{\"frames\": [\"images/0.png\"], \"rating\": 0}\n";
  const std::string valid[] = {
      "{\"frames\": [\"images/1.png\"], \"rating\": 2, \"teacher\": \"gemini\", \"text\": \"a\\u00e9\"}",
      "{\"inputs\": [[0.5, -1e3]], \"rating\": 1, \"actions\": [{\"a\": 1}]}",
  };
  erlvlm::fuzz::Mutator mutate(3, "{}[]\",:0123456789.-e\\u/ ");
  int loaded = 0;
  for (int i = 0; i < 800; ++i) {
    const std::string line = mutate(valid[i % 2]);
    std::ofstream(dir + "/ratings.jsonl", std::ios::trunc) << first << line << "\n";
    try {
      auto data = load_rating_dataset(dir, false);
      if (!data.entries.back().frames.empty()) load_frames(data, 4, 2);
      ++loaded;
    } catch (const Error&) {
    } catch (const std::exception& e) {
      FAIL() << "not an erlvlm::Error: " << e.what() << " for: " << line;
    }
  }
  EXPECT_GT(loaded, 0);
}

}  // namespace
}  // namespace erlvlm::reward
