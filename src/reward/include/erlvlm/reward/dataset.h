#pragma once
// Offline rating datasets.
//
// A dataset is a folder with
//   dataset.yaml   num_ratings: 3, rating_labels: [Bad, Average, Good], task_description: "..."
//   ratings.jsonl  one JSON object per rated segment:
//                  {"frames": ["images/000001.png", ...], "rating": 2,
//                   "actions": [...], "teacher": "gemini:gemini-1.5-flash", "text": "..."}
//                  frames: image paths relative to the folder (1 or more; the same count on
//                  every line); rating: integer in 0..num_ratings-1; the rest optional.
//                  Instead of frames, a line may give "inputs": [[...], ...] (one state-action
//                  vector per step) for the state-action reward net.
#include <torch/torch.h>

#include <string>
#include <vector>

namespace erlvlm::reward {

struct RatingEntry {
  std::vector<std::string> frames;  // paths relative to the dataset folder
  std::vector<std::vector<float>> inputs;
  int64_t rating = 0;
  std::string teacher, text;
  int line = 0;  // line number in ratings.jsonl, for messages
};

// More classes than any rating scale uses; a larger num_ratings is a typo or a hostile file.
constexpr int64_t kMaxNumRatings = 100;

struct DatasetInfo {
  int64_t num_ratings = 3;
  std::vector<std::string> rating_labels;
  std::string task_description;
};

struct RatingDataset {
  std::string dir;
  DatasetInfo info;
  std::vector<RatingEntry> entries;
  int64_t segment_length = 1;

  std::vector<int64_t> labels() const;
  std::vector<int64_t> class_counts() const;
};

struct DatasetLoadOptions {
  bool require_two_classes = true;
  // Accept frame paths that are absolute or climb out of the dataset folder with "..".
  bool allow_outside_paths = false;
};

// Parses dataset.yaml and ratings.jsonl. Every problem is an erlvlm::Error naming the file and
// line: a missing or non-regular file, malformed JSON, a key given twice on a line, a rating
// outside 0..n-1, num_ratings outside 2..kMaxNumRatings, frames of unequal counts, a frame path
// that is empty, holds a NUL or leaves the folder (unless allow_outside_paths), an empty
// dataset, a dataset with a single class (require_two_classes).
RatingDataset load_rating_dataset(const std::string& dir, const DatasetLoadOptions& options);
RatingDataset load_rating_dataset(const std::string& dir, bool require_two_classes = true);

// Decodes and resizes every frame: uint8 [N, H, 3, S, S]. A missing, unreadable, non-regular,
// oversized or undecodable image is an error naming the image and its line. Decodes on
// `threads` threads.
torch::Tensor load_frames(const RatingDataset& data, int64_t image_size, int threads = 2);
// State-action inputs: float [N, H, D].
torch::Tensor load_inputs(const RatingDataset& data);

void write_dataset_info(const std::string& dir, const DatasetInfo& info);

}  // namespace erlvlm::reward
