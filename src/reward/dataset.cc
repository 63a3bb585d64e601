#include "erlvlm/reward/dataset.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <filesystem>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <system_error>
#include <thread>

#include "erlvlm/core/config.h"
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
  YAML::Node y = load_yaml_file(path, "rating dataset's info file");
  if (!y.IsMap()) throw Error(path + ": must be a map (num_ratings, rating_labels, task_description)");
  DatasetInfo info;
  try {
    if (!y["num_ratings"]) throw Error(path + ": missing num_ratings");
    info.num_ratings = y["num_ratings"].as<int64_t>();
    if (info.num_ratings < 2 || info.num_ratings > kMaxNumRatings)
      throw Error(path + ": num_ratings must be in 2.." + std::to_string(kMaxNumRatings) + ", got " +
                  std::to_string(info.num_ratings));
    if (y["rating_labels"]) info.rating_labels = y["rating_labels"].as<std::vector<std::string>>();
    if (y["task_description"]) info.task_description = y["task_description"].as<std::string>();
  } catch (const YAML::Exception& e) {
    throw Error(path + ":" + std::to_string(e.mark.line + 1) + ": bad value: " + e.msg);
  }
  if (info.rating_labels.empty())
    for (int64_t i = 0; i < info.num_ratings; ++i) info.rating_labels.push_back(std::to_string(i));
  if (static_cast<int64_t>(info.rating_labels.size()) != info.num_ratings)
    throw Error(path + ": rating_labels has " + std::to_string(info.rating_labels.size()) +
                " labels but num_ratings is " + std::to_string(info.num_ratings));
  return info;
}

// `text` with control characters (a JSON string may hold "\n" or "\u0000") shown as '?', so
// that an error quoting it stays one line.
std::string printable(std::string text) {
  for (char& c : text)
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) c = '?';
  return text;
}

// Parses one line of ratings.jsonl. nlohmann keeps the last of a key given twice, so a line
// that says two things is refused instead of silently meaning one of them.
json parse_line(const std::string& line, const std::string& where) {
  std::vector<std::set<std::string>> keys;  // the keys of each object open at this point
  std::string duplicate;
  json::parser_callback_t track = [&](int, json::parse_event_t event, json& parsed) {
    if (event == json::parse_event_t::object_start) {
      keys.emplace_back();
    } else if (event == json::parse_event_t::object_end) {
      keys.pop_back();
    } else if (event == json::parse_event_t::key && duplicate.empty() &&
               !keys.back().insert(parsed.get<std::string>()).second) {
      duplicate = parsed.get<std::string>();
    }
    return true;
  };
  json j;
  try {
    j = json::parse(line, track);
  } catch (const json::exception& e) {
    throw Error(where + "malformed JSON (" + std::string(e.what()) + ")");
  }
  if (!duplicate.empty()) throw Error(where + "key \"" + printable(duplicate) + "\" given twice");
  return j;
}

// Why a frame path is refused, or "" when it is fine. The README promises frames relative to
// the dataset folder; a path leaving it would read any file the user can read.
std::string frame_path_problem(const std::string& frame, bool allow_outside_paths) {
  const std::string problem = relative_path_problem(frame, "the dataset folder");
  if (problem.empty() || frame.empty() || frame.find('\0') != std::string::npos) return problem;
  if (allow_outside_paths) return "";
  return problem + " (frames are relative to the dataset folder; --allow-outside-paths allows others)";
}

}  // namespace

RatingDataset load_rating_dataset(const std::string& dir, const DatasetLoadOptions& options) {
  if (!fs::is_directory(dir)) throw Error(dir + ": rating dataset folder not found");
  RatingDataset data;
  data.dir = dir;
  data.info = load_info(dir);
  auto path = (fs::path(dir) / "ratings.jsonl").string();
  const std::string text = read_regular_file(path, kMaxRatingsFileBytes, "ratings file");
  int number = 0;
  size_t segment_length = 0;
  for (size_t begin = 0, end; begin < text.size(); begin = end + 1) {
    end = std::min(text.find('\n', begin), text.size());
    const std::string line = text.substr(begin, end - begin);
    ++number;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string where = path + ":" + std::to_string(number) + ": ";
    json j = parse_line(line, where);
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
        const auto& frame = f.get_ref<const std::string&>();
        const std::string problem = frame_path_problem(frame, options.allow_outside_paths);
        if (!problem.empty()) throw Error(where + "frame path '" + printable(frame) + "' " + problem);
        e.frames.push_back(frame);
      }
    } else if (j.contains("inputs")) {
      try {
        e.inputs = j["inputs"].get<std::vector<std::vector<float>>>();
      } catch (const json::exception&) {
        throw Error(where + "\"inputs\" must be a list of number lists");
      }
      if (e.inputs.empty() || e.inputs[0].empty()) throw Error(where + "\"inputs\" is empty");
      for (const auto& step : e.inputs)
        for (float v : step)
          if (!std::isfinite(v)) throw Error(where + "\"inputs\" holds a number too large for a float");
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
  if (options.require_two_classes) {
    auto counts = data.class_counts();
    int present = 0;
    for (auto c : counts) present += c > 0;
    if (present < 2)
      throw Error(path + ": every segment has the same rating; the rating model needs at least two classes");
  }
  return data;
}

RatingDataset load_rating_dataset(const std::string& dir, bool require_two_classes) {
  DatasetLoadOptions options;
  options.require_two_classes = require_two_classes;
  return load_rating_dataset(dir, options);
}

torch::Tensor load_frames(const RatingDataset& data, int64_t image_size, int threads) {
  const int64_t n = static_cast<int64_t>(data.entries.size());
  const int64_t h = data.segment_length;
  if (image_size < 1) throw Error("image_size must be >= 1, got " + std::to_string(image_size));
  for (const auto& e : data.entries)
    if (e.frames.empty())
      throw Error(data.dir + "/ratings.jsonl:" + std::to_string(e.line) + ": no frames (image net needs images)");
  torch::Tensor out;
  try {
    out = torch::empty({n, h, 3, image_size, image_size}, torch::kUInt8);
  } catch (const std::exception&) {  // c10::Error's text is many lines, with a backtrace
    throw Error(data.dir + ": cannot allocate " +
                std::to_string(static_cast<double>(n) * h * 3 * image_size * image_size / 1e9) +
                " GB for the frames of " + std::to_string(n) + " segments at image_size " +
                std::to_string(image_size));
  }
  uint8_t* base = out.data_ptr<uint8_t>();
  const int64_t plane = image_size * image_size;
  std::atomic<int64_t> next{0};
  std::mutex error_mutex;
  std::string first_error;
  // Runs on the pool's threads: nothing may escape it (std::terminate), so every failure
  // becomes first_error.
  auto worker = [&] {
    for (int64_t i; (i = next.fetch_add(1)) < n;) {
      const auto& e = data.entries[i];
      for (int64_t t = 0; t < h; ++t) {
        auto file = (fs::path(data.dir) / e.frames[t]).string();
        std::string failure;
        try {
          Image img = load_image(file);
          img = resize_image(img, static_cast<int>(image_size), static_cast<int>(image_size));
          uint8_t* dst = base + ((i * h + t) * 3) * plane;
          for (int64_t p = 0; p < plane; ++p)  // HWC -> CHW
            for (int c = 0; c < 3; ++c) dst[c * plane + p] = img.pixels[p * 3 + c];
        } catch (const Error& err) {
          failure = err.what();  // names the file
        } catch (const std::exception& err) {
          failure = file + ": " + err.what();
        } catch (...) {
          failure = file + ": unknown error";
        }
        if (!failure.empty()) {
          std::lock_guard<std::mutex> lock(error_mutex);
          if (first_error.empty()) first_error = failure + " (ratings.jsonl line " + std::to_string(e.line) + ")";
          next = n;
          return;
        }
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < std::max(1, threads); ++t) {
    try {
      pool.emplace_back(worker);
    } catch (const std::system_error&) {
      break;  // no more threads to be had: the ones running (and this one) do the work
    }
  }
  worker();
  for (auto& t : pool) t.join();
  if (!first_error.empty()) throw Error(first_error);
  return out;
}

torch::Tensor load_inputs(const RatingDataset& data) {
  const int64_t n = static_cast<int64_t>(data.entries.size());
  const int64_t h = data.segment_length;
  if (data.entries.empty() || data.entries[0].inputs.empty())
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
