#pragma once
// A small rating dataset whose true value is known, for the README's first run and for tests:
// each image shows a red cube on a table at horizontal position x in [0, 1] (x = 1: the cube
// reached the dark goal at the right edge). The true value is x; the rating is
// min(n-1, floor(n x^2)) (so high ratings are rare, as early in RL) and a fraction `noise` of
// the labels is replaced by a different, random class (a VLM's mistakes).
#include <cstdint>
#include <string>
#include <vector>

namespace erlvlm::reward {

struct ExampleDatasetOptions {
  int64_t count = 600;
  int64_t image_size = 96;
  int64_t num_ratings = 3;
  double noise = 0.15;
  uint64_t seed = 1;
};

struct ExampleItem {
  std::string frame;  // relative to the dataset folder
  double value;       // true x
  int64_t true_rating;
  int64_t rating;     // possibly corrupted label written to ratings.jsonl
};

// Writes DIR/images/*.png, ratings.jsonl, dataset.yaml and truth.csv (frame, value, true
// rating, label). Returns the items.
std::vector<ExampleItem> write_example_dataset(const std::string& dir,
                                               const ExampleDatasetOptions& options);

}  // namespace erlvlm::reward
