#include "erlvlm/teacher/store.h"

#include <openssl/evp.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <set>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"

namespace fs = std::filesystem;

namespace erlvlm::teacher {

std::string sha256_hex(const void* data, size_t size) {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  if (EVP_Digest(data, size, digest, &len, EVP_sha256(), nullptr) != 1)
    throw Error("SHA-256 failed (OpenSSL)");
  static const char* hex = "0123456789abcdef";
  std::string out;
  for (unsigned int i = 0; i < len; ++i) {
    out += hex[digest[i] >> 4];
    out += hex[digest[i] & 15];
  }
  return out;
}

AnswerStore::AnswerStore(std::string dir) : dir_(std::move(dir)) {
  std::error_code ec;
  fs::create_directories(fs::path(dir_) / "entries", ec);
  fs::create_directories(fs::path(dir_) / "images", ec);
  if (ec) throw Error("answer store " + dir_ + ": cannot create folder (" + ec.message() + ")");
}

std::string AnswerStore::entry_path(const std::string& key) const {
  return (fs::path(dir_) / "entries" / key.substr(0, 2) / (key + ".json")).string();
}

std::optional<nlohmann::json> AnswerStore::get(const std::string& key) const {
  std::string path = entry_path(key);
  std::error_code ec;
  if (!fs::exists(path, ec)) return std::nullopt;
  try {
    return nlohmann::json::parse(read_file(path));
  } catch (const nlohmann::json::exception&) {
    return std::nullopt;  // a damaged entry is asked again (and overwritten)
  }
}

void AnswerStore::put(const std::string& key, nlohmann::json entry,
                      const std::vector<std::vector<uint8_t>>& frame_pngs) {
  // One writer at a time: two workers may write the same image, and write_file_atomic's
  // temporary name is per process.
  std::lock_guard<std::mutex> lock(mutex_);
  nlohmann::json hashes = nlohmann::json::array();
  for (const auto& png : frame_pngs) {
    std::string h = sha256_hex(png.data(), png.size());
    hashes.push_back(h);
    std::string path = (fs::path(dir_) / "images" / (h + ".png")).string();
    std::error_code ec;
    if (!fs::exists(path, ec))
      write_file_atomic(path, std::string(png.begin(), png.end()));
  }
  entry["frames"] = hashes;
  entry["key"] = key;
  std::string path = entry_path(key);
  std::error_code ec;
  fs::create_directories(fs::path(path).parent_path(), ec);
  write_file_atomic(path, entry.dump(1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n");
}

void AnswerStore::record_sent(const std::string& key) {
  std::lock_guard<std::mutex> lock(mutex_);
  std::ofstream out(fs::path(dir_) / "sent.jsonl", std::ios::app);
  out << nlohmann::json{{"key", key}, {"time", static_cast<int64_t>(std::time(nullptr))}}.dump() << "\n";
  out.flush();
  if (!out) throw Error("answer store " + dir_ + ": cannot write sent.jsonl (disk full?)");
}

int64_t AnswerStore::sent_count() const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::ifstream in(fs::path(dir_) / "sent.jsonl");
  int64_t n = 0;
  for (std::string line; std::getline(in, line);) n += !line.empty();
  return n;
}

namespace {

using nlohmann::json;

std::string utc_now() {
  std::time_t t = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
  return buf;
}

// Stage 1's part of a key. Its layout is the first store version's: a new setting enters the
// generation settings only when set, so answers stored before it stay reachable.
json analysis_fields(const QueryIdentity& q) {
  return {{"teacher", q.teacher}, {"analysis_model", q.analysis_model}, {"generation", q.generation},
          {"system", q.system}, {"texts", q.texts}, {"images", q.image_hashes}};
}

json stage_json(const StageRecord& s) {
  json j = {{"name", s.name}, {"model", s.model}, {"text", s.text}, {"latency_s", s.latency_s},
            {"input_tokens", s.input_tokens}, {"output_tokens", s.output_tokens},
            {"reasoning_tokens", s.reasoning_tokens}, {"attempts", s.attempts}};
  json sent = json::parse(s.sent, nullptr, false);
  if (!s.sent.empty() && !sent.is_discarded()) j["sent"] = std::move(sent);
  return j;
}

StageRecord stage_from(const json& j) {
  StageRecord s;
  s.name = j.value("name", "");
  s.model = j.value("model", "");
  s.text = j.value("text", "");
  s.latency_s = j.value("latency_s", 0.0);
  s.input_tokens = j.value("input_tokens", int64_t{0});
  s.output_tokens = j.value("output_tokens", int64_t{0});
  s.reasoning_tokens = j.value("reasoning_tokens", int64_t{0});
  s.attempts = j.value("attempts", 0);
  if (j.contains("sent")) s.sent = j["sent"].dump();
  return s;
}

}  // namespace

std::string analysis_key(const QueryIdentity& q) {
  json k = analysis_fields(q);
  k["stage"] = "analysis";
  return sha256_hex(k.dump());
}

std::string query_key(const QueryIdentity& q) {
  json k = analysis_fields(q);
  k.update({{"rating_model", q.rating_model}, {"type", q.type}, {"rating_prompt", q.rating_prompt},
            {"choices", q.choices}, {"list_size", q.list_size}});
  return sha256_hex(k.dump());
}

std::optional<StoredAnswer> AnswerStore::get_answer(const std::string& key) const {
  auto e = get(key);
  if (!e) return std::nullopt;
  try {
    StoredAnswer a;
    a.type = e->value("type", "");
    a.teacher = e->value("teacher", "");
    a.task = e->value("task", "");
    a.labels = e->value("labels", std::vector<std::string>{});
    a.actions = e->value("actions", std::vector<std::string>{});
    a.values = e->at("values").get<std::vector<int>>();
    a.per_transition = e->contains("transition_ratings");
    for (const auto& s : e->at("stages")) a.answer.stages.push_back(stage_from(s));
    a.answer.key = e->value("key", "");
    const int lo = a.type == "rating" ? 0 : -1;
    const int hi = a.type == "rating" ? static_cast<int>(a.labels.size()) - 1 : 1;
    if (a.values.empty() || (a.type != "rating" && a.type != "preference")) return std::nullopt;
    for (int v : a.values)
      if (v < lo || v > hi) return std::nullopt;
    return a;
  } catch (const json::exception&) {
    return std::nullopt;
  }
}

void AnswerStore::put_answer(const std::string& key, const StoredAnswer& a,
                             const std::vector<std::vector<uint8_t>>& frame_pngs) {
  json stages = json::array();
  for (const auto& s : a.answer.stages) stages.push_back(stage_json(s));
  json e = {{"type", a.type}, {"teacher", a.teacher}, {"task", a.task}, {"labels", a.labels},
            {"values", a.values}, {"stages", stages}, {"analysis", a.answer.analysis()},
            {"latency_s", a.answer.latency_s}, {"input_tokens", a.answer.input_tokens},
            {"output_tokens", a.answer.output_tokens}, {"reasoning_tokens", a.answer.reasoning_tokens},
            {"time", utc_now()}, {"actions", a.actions}};
  if (a.type == "rating") {
    e["rating"] = a.values.back();
    e["label"] = a.labels.at(a.values.back());
    if (a.per_transition) e["transition_ratings"] = a.values;
  } else {
    e["preference"] = a.values.at(0);
  }
  put(key, std::move(e), frame_pngs);
}

std::optional<StageRecord> AnswerStore::get_analysis(const std::string& key) const {
  auto e = get(key);
  if (!e || !e->contains("text") || !(*e)["text"].is_string()) return std::nullopt;
  StageRecord s;
  s.name = "analysis";
  s.model = e->value("model", "");
  s.text = (*e)["text"];
  return s;
}

void AnswerStore::put_analysis(const std::string& key, const std::string& teacher, const StageRecord& stage) {
  json e = stage_json(stage);
  e.erase("name");
  e.erase("attempts");
  e.update({{"type", "analysis"}, {"teacher", teacher}, {"time", utc_now()}});
  put(key, std::move(e), {});
}

void AnswerStore::record_failure(const std::string& type, const std::string& teacher, const std::string& task,
                                 const Answer& failed) {
  json stages = json::array();
  for (const auto& s : failed.stages) stages.push_back({{"name", s.name}, {"text", s.text}, {"attempts", s.attempts}});
  json line = {{"key", failed.key}, {"type", type}, {"teacher", teacher}, {"task", task},
               {"failure", failure_name(failed.failure)}, {"error", failed.error}, {"stages", stages},
               {"time", utc_now()}};
  std::lock_guard<std::mutex> lock(mutex_);
  std::ofstream out(fs::path(dir_) / "failures.jsonl", std::ios::app);
  out << line.dump(-1, ' ', false, json::error_handler_t::replace) << "\n";
}

std::string default_store_dir() {
  const char* xdg = std::getenv("XDG_CACHE_HOME");
  if (xdg && fs::path(xdg).is_absolute()) return (fs::path(xdg) / "erlvlm" / "answers").string();
  const char* home = std::getenv("HOME");
  if (home && fs::path(home).is_absolute()) return (fs::path(home) / ".cache" / "erlvlm" / "answers").string();
  throw Error("no folder for the answer store: set XDG_CACHE_HOME or HOME, or give teacher.cache_dir "
              "(--cache-dir), or --no-cache");
}

std::vector<std::string> AnswerStore::keys() const {
  std::vector<std::string> out;
  std::error_code ec;
  fs::path root = fs::path(dir_) / "entries";
  if (!fs::exists(root, ec)) return out;
  for (const auto& e : fs::recursive_directory_iterator(root, ec)) {
    if (e.is_regular_file() && e.path().extension() == ".json") out.push_back(e.path().stem());
  }
  std::sort(out.begin(), out.end());
  return out;
}

namespace {

std::string yaml_quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    if (c == '\n') { out += "\\n"; continue; }
    out += c;
  }
  return out + "\"";
}

}  // namespace

ExportSummary export_dataset(const std::string& store_dir, const std::string& out_dir,
                             const ExportOptions& options) {
  AnswerStore store(store_dir);
  ExportSummary summary;
  std::error_code ec;
  if (fs::exists(fs::path(out_dir) / "ratings.jsonl", ec) && !options.overwrite)
    throw Error(out_dir + " already holds a ratings.jsonl (pass overwrite to replace it)");
  fs::create_directories(fs::path(out_dir) / "images", ec);
  if (ec) throw Error(out_dir + ": cannot create folder (" + ec.message() + ")");

  std::string task;
  nlohmann::json labels;
  std::string lines;
  std::set<size_t> lengths;  // frames per line: the dataset needs one length
  int image_index = 0;
  std::map<std::string, std::string> written;  // image hash -> relative path
  auto image_path = [&](const std::string& hash) {
    auto it = written.find(hash);
    if (it != written.end()) return it->second;
    char name[32];
    std::snprintf(name, sizeof name, "images/%06d.png", image_index++);
    fs::path src = fs::path(store_dir) / "images" / (hash + ".png");
    fs::copy_file(src, fs::path(out_dir) / name, fs::copy_options::overwrite_existing, ec);
    if (ec) throw Error("answer store: missing image " + src.string() + " (" + ec.message() + ")");
    return written[hash] = name;
  };
  for (const auto& key : store.keys()) {
    auto e = store.get(key);
    if (!e || !e->contains("rating") || (*e)["rating"].is_null()) continue;
    ++summary.entries;
    std::string t = e->value("task", "");
    if (!options.task.empty() && t != options.task) {
      ++summary.skipped;
      continue;
    }
    if (summary.ratings == 0) {
      task = t;
      labels = (*e)["labels"];
    } else if (t != task || (*e)["labels"] != labels) {
      throw Error("answer store " + store_dir +
                  " mixes tasks or rating scales; export one task at a time ('" + task +
                  "' and '" + t + "')");
    }
    const auto& frames = (*e)["frames"];
    const auto& actions = e->value("actions", nlohmann::json::array());
    const auto& per_transition = e->value("transition_ratings", nlohmann::json::array());
    // frame_hashes -> one line, if it has the wanted number of frames.
    auto emit = [&](const std::vector<std::string>& frame_hashes, nlohmann::json action_list, int rating) {
      if (options.frames > 0 && static_cast<int>(frame_hashes.size()) != options.frames) {
        ++summary.other_length;
        return;
      }
      lengths.insert(frame_hashes.size());
      nlohmann::json frame_list = nlohmann::json::array();
      for (const auto& h : frame_hashes) frame_list.push_back(image_path(h));
      nlohmann::json line;
      line["frames"] = std::move(frame_list);
      line["rating"] = rating;
      if (!action_list.empty()) line["actions"] = std::move(action_list);
      line["teacher"] = e->value("teacher", "");
      line["text"] = e->value("analysis", "");
      lines += line.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
      ++summary.ratings;
    };
    if (frames.size() > 1 && per_transition.size() + 1 == frames.size()) {
      for (size_t i = 0; i < per_transition.size(); ++i) {
        nlohmann::json acts = nlohmann::json::array();
        if (i < actions.size()) acts.push_back(actions[i]);
        emit({frames[i].get<std::string>(), frames[i + 1].get<std::string>()}, acts,
             per_transition[i].get<int>());
      }
    } else {
      emit(frames.get<std::vector<std::string>>(), actions, (*e)["rating"].get<int>());
    }
  }
  if (lengths.size() > 1)
    throw Error("answer store " + store_dir + " holds segments of " + std::to_string(*lengths.begin()) + " and " +
                std::to_string(*lengths.rbegin()) +
                " frames; a rating dataset has one length: export with frames=N (--frames N)");
  if (summary.ratings == 0) throw Error("answer store " + store_dir + ": no ratings to export");
  write_file_atomic((fs::path(out_dir) / "ratings.jsonl").string(), lines);
  std::string yaml = "num_ratings: " + std::to_string(labels.is_array() ? labels.size() : 0) +
                     "\nrating_labels: [";
  if (labels.is_array()) {
    for (size_t i = 0; i < labels.size(); ++i)
      yaml += (i ? ", " : "") + yaml_quote(labels[i].get<std::string>());
  }
  yaml += "]\ntask_description: " + yaml_quote(task) + "\n";
  write_file_atomic((fs::path(out_dir) / "dataset.yaml").string(), yaml);
  return summary;
}

}  // namespace erlvlm::teacher
