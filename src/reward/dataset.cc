#include "erlvlm/reward/dataset.h"

#include <yaml-cpp/yaml.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <thread>

#include "erlvlm/core/error.h"
#include "erlvlm/core/image.h"
#include "erlvlm/core/system.h"

namespace erlvlm::reward {
namespace fs = std::filesystem;
using nlohmann::json;

std::vector<int64_t> RatingDataset::labels() const {
  std::vector<int64_t> out;
  out.reserve(entries.size());
  for (const auto& e : entries) out.push_back(e.rating);
  return out;
}

std::vector<int64_t> RatingDataset::class_counts() const {
  std::vector<int64_t> counts(info.num_ratings, 0);
  for (const auto& e : entries) ++counts[e.rating];
  return counts;
}

namespace {

DatasetInfo load_info(const std::string& dir) {
  auto path = (fs::path(dir) / "dataset.yaml").string();
  if (!fs::exists(path)) throw Error(path + ": not found (a rating dataset needs dataset.yaml)");
  YAML::Node y;
  try {
    y = YAML::LoadFile(path);
  } catch (const YAML::Exception& e) {
    throw Error(path + ":" + std::to_string(e.mark.line + 1) + ": malformed YAML: " + e.msg);
  }
  DatasetInfo info;
  try {
    if (!y["num_ratings"]) throw Error(path + ": missing num_ratings");
    info.num_ratings = y["num_ratings"].as<int64_t>();
    if (y["rating_labels"]) info.rating_labels = y["rating_labels"].as<std::vector<std::string>>();
    if (y["task_description"]) info.task_description = y["task_description"].as<std::string>();
  } catch (const YAML::Exception& e) {
    throw Error(path + ":" + std::to_string(e.mark.line + 1) + ": bad value: " + e.msg);
  }
  if (info.num_ratings < 2) throw Error(path + ": num_ratings must be >= 2");
  if (info.rating_labels.empty())
    for (int64_t i = 0; i < info.num_ratings; ++i) info.rating_labels.push_back(std::to_string(i));
  if (static_cast<int64_t>(info.rating_labels.size()) != info.num_ratings)
    throw Error(path + ": rating_labels has " + std::to_string(info.rating_labels.size()) +
                " labels but num_ratings is " + std::to_string(info.num_ratings));
  return info;
}

}  // namespace

RatingDataset load_rating_dataset(const std::string& dir, bool require_two_classes) {
  if (!fs::is_directory(dir)) throw Error(dir + ": rating dataset folder not found");
  RatingDataset data;
  data.dir = dir;
  data.info = load_info(dir);
  auto path = (fs::path(dir) / "ratings.jsonl").string();
  std::ifstream in(path);
  if (!in) throw Error(path + ": not found");
  std::string line;
  int number = 0;
  size_t segment_length = 0;
  while (std::getline(in, line)) {
    ++number;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string where = path + ":" + std::to_string(number) + ": ";
    json j;
    try {
      j = json::parse(line);
    } catch (const json::exception& e) {
      throw Error(where + "malformed JSON (" + std::string(e.what()) + ")");
    }
    if (!j.is_object()) throw Error(where + "expected a JSON object");
    RatingEntry e;
    e.line = number;
    if (!j.contains("rating") || !j["rating"].is_number_integer())
      throw Error(where + "missing or non-integer \"rating\"");
    e.rating = j["rating"].get<int64_t>();
    if (e.rating < 0 || e.rating >= data.info.num_ratings)
      throw Error(where + "rating " + std::to_string(e.rating) + " outside 0.." +
                  std::to_string(data.info.num_ratings - 1));
    if (j.contains("frames")) {
      if (!j["frames"].is_array() || j["frames"].empty())
        throw Error(where + "\"frames\" must be a non-empty list of image paths");
      for (const auto& f : j["frames"]) {
        if (!f.is_string()) throw Error(where + "\"frames\" must hold strings");
        e.frames.push_back(f.get<std::string>());
      }
    } else if (j.contains("inputs")) {
      try {
        e.inputs = j["inputs"].get<std::vector<std::vector<float>>>();
      } catch (const json::exception&) {
        throw Error(where + "\"inputs\" must be a list of number lists");
      }
      if (e.inputs.empty()) throw Error(where + "\"inputs\" is empty");
    } else {
      throw Error(where + "needs \"frames\" (image paths) or \"inputs\" (state-action vectors)");
    }
    size_t len = e.frames.empty() ? e.inputs.size() : e.frames.size();
    if (segment_length == 0) segment_length = len;
    if (len != segment_length)
      throw Error(where + "segment of " + std::to_string(len) + " steps; earlier lines have " +
                  std::to_string(segment_length));
    if (j.contains("teacher") && j["teacher"].is_string()) e.teacher = j["teacher"];
    if (j.contains("text") && j["text"].is_string()) e.text = j["text"];
    data.entries.push_back(std::move(e));
  }
  if (data.entries.empty()) throw Error(path + ": the dataset is empty");
  data.segment_length = static_cast<int64_t>(segment_length);
  if (require_two_classes) {
    auto counts = data.class_counts();
    int present = 0;
    for (auto c : counts) present += c > 0;
    if (present < 2)
      throw Error(path + ": every segment has the same rating; the rating model needs at least two classes");
  }
  return data;
}

torch::Tensor load_frames(const RatingDataset& data, int64_t image_size, int threads) {
  const int64_t n = static_cast<int64_t>(data.entries.size());
  const int64_t h = data.segment_length;
  for (const auto& e : data.entries)
    if (e.frames.empty())
      throw Error(data.dir + "/ratings.jsonl:" + std::to_string(e.line) + ": no frames (image net needs images)");
  auto out = torch::empty({n, h, 3, image_size, image_size}, torch::kUInt8);
  uint8_t* base = out.data_ptr<uint8_t>();
  const int64_t plane = image_size * image_size;
  std::atomic<int64_t> next{0};
  std::mutex error_mutex;
  std::string first_error;
  auto worker = [&] {
    for (int64_t i; (i = next.fetch_add(1)) < n;) {
      const auto& e = data.entries[i];
      for (int64_t t = 0; t < h; ++t) {
        auto file = (fs::path(data.dir) / e.frames[t]).string();
        try {
          Image img = load_image(file);
          img = resize_image(img, static_cast<int>(image_size), static_cast<int>(image_size));
          uint8_t* dst = base + ((i * h + t) * 3) * plane;
          for (int64_t p = 0; p < plane; ++p)  // HWC -> CHW
            for (int c = 0; c < 3; ++c) dst[c * plane + p] = img.pixels[p * 3 + c];
        } catch (const Error& err) {
          std::lock_guard<std::mutex> lock(error_mutex);
          if (first_error.empty())
            first_error = std::string(err.what()) + " (ratings.jsonl line " + std::to_string(e.line) + ")";
          next = n;
          return;
        }
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < std::max(1, threads); ++t) pool.emplace_back(worker);
  worker();
  for (auto& t : pool) t.join();
  if (!first_error.empty()) throw Error(first_error);
  return out;
}

torch::Tensor load_inputs(const RatingDataset& data) {
  const int64_t n = static_cast<int64_t>(data.entries.size());
  const int64_t h = data.segment_length;
  if (data.entries[0].inputs.empty())
    throw Error(data.dir + "/ratings.jsonl: no \"inputs\" (the state-action net needs them)");
  const int64_t d = static_cast<int64_t>(data.entries[0].inputs[0].size());
  auto out = torch::empty({n, h, d}, torch::kFloat32);
  auto acc = out.accessor<float, 3>();
  for (int64_t i = 0; i < n; ++i) {
    const auto& e = data.entries[i];
    for (int64_t t = 0; t < h; ++t) {
      if (static_cast<int64_t>(e.inputs.at(t).size()) != d)
        throw Error(data.dir + "/ratings.jsonl:" + std::to_string(e.line) + ": input of length " +
                    std::to_string(e.inputs[t].size()) + ", expected " + std::to_string(d));
      for (int64_t k = 0; k < d; ++k) acc[i][t][k] = e.inputs[t][k];
    }
  }
  return out;
}

void write_dataset_info(const std::string& dir, const DatasetInfo& info) {
  YAML::Emitter e;
  e << YAML::BeginMap;
  e << YAML::Key << "num_ratings" << YAML::Value << info.num_ratings;
  e << YAML::Key << "rating_labels" << YAML::Value << YAML::Flow << info.rating_labels;
  e << YAML::Key << "task_description" << YAML::Value << info.task_description;
  e << YAML::EndMap;
  write_file_atomic((fs::path(dir) / "dataset.yaml").string(), std::string(e.c_str()) + "\n");
}

}  // namespace erlvlm::reward
