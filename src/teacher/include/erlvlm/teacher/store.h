#pragma once
// The persistent, content-addressed answer store. The key of a query is a SHA-256 over the
// teacher kind, the models, the generation settings, the rendered prompt texts and the bytes of
// every image sent, so a repeated query is answered from disk with no request, and a change to
// any of those asks again.
//
// Layout of a store folder:
//   entries/<k0k1>/<key>.json   one successful answer: rating, label, the raw text of each stage
//                               and the generation fields it was sent, latency, tokens, time, the
//                               segment's frames (by image hash), actions, task and scale.
//   images/<sha256>.png         the segment frames, content-addressed (shared between entries)
//   failures.jsonl              one line per failed query (kind, error, stage texts, time): an
//                               audit log, never served as an answer, so the query is asked again.
//   sent.jsonl                  one line per query about to be sent (its key and time), written
//                               before the request: the queries paid for, whatever was answered.
// API keys are never written to the store.
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "erlvlm/core/image.h"
#include "erlvlm/teacher/teacher.h"

namespace erlvlm::teacher {

std::string sha256_hex(const void* data, size_t size);
inline std::string sha256_hex(const std::string& s) { return sha256_hex(s.data(), s.size()); }

// What decides a query's answer; its SHA-256 is the query's key.
struct QueryIdentity {
  std::string teacher;                    // the kind: gemini | openai
  std::string analysis_model, rating_model;
  nlohmann::json generation;              // the generation settings asked for
  std::string system;
  std::vector<std::string> texts;         // stage-1 texts, before each image and after the last
  std::vector<std::string> image_hashes;  // SHA-256 of each image sent
  std::string type;                       // rating | preference
  std::string rating_prompt;              // with a marker where the analysis goes
  std::vector<std::string> choices;
  int list_size = 0;
};
// Stage 1 alone (its answer is kept on its own, so that a query whose rating stage failed, or
// another rating model, does not pay for the same analysis again) and the whole query.
std::string analysis_key(const QueryIdentity& q);
std::string query_key(const QueryIdentity& q);

// A successful answer as the store keeps it.
struct StoredAnswer {
  std::string type;                  // rating | preference
  std::string teacher;               // "kind:model"
  std::string task;
  std::vector<std::string> labels;
  std::vector<std::string> actions;
  std::vector<int> values;           // the ratings (the last is the segment's) or the preference
  bool per_transition = false;       // a multi-frame rating: transition_ratings are kept
  Answer answer;                     // stages, latency, tokens
};

class AnswerStore {
 public:
  explicit AnswerStore(std::string dir);  // creates the folder
  const std::string& dir() const { return dir_; }

  std::optional<nlohmann::json> get(const std::string& key) const;
  // Writes the entry atomically (and the frames' PNGs, once each).
  void put(const std::string& key, nlohmann::json entry,
           const std::vector<std::vector<uint8_t>>& frame_pngs);

  // The answer under `key`; none when absent, damaged, or of another shape (a value off its
  // scale, an older format): such a query is asked again and its entry overwritten.
  std::optional<StoredAnswer> get_answer(const std::string& key) const;
  void put_answer(const std::string& key, const StoredAnswer& a,
                  const std::vector<std::vector<uint8_t>>& frame_pngs);
  // A stage-1 answer kept on its own (see analysis_key).
  std::optional<StageRecord> get_analysis(const std::string& key) const;
  void put_analysis(const std::string& key, const std::string& teacher, const StageRecord& stage);
  // A failed query, appended to failures.jsonl.
  void record_failure(const std::string& type, const std::string& teacher, const std::string& task,
                      const Answer& failed);
  // A query that is about to cost a request, recorded before it is sent; and how many were
  // recorded. A run killed after paying counts those queries on resume (teacher.budget).
  void record_sent(const std::string& key);
  int64_t sent_count() const;
  std::vector<std::string> keys() const;

 private:
  std::string entry_path(const std::string& key) const;
  std::string dir_;
  mutable std::mutex mutex_;
};

// The user's answer store, shared by every command that asks a VLM:
// $XDG_CACHE_HOME/erlvlm/answers, else $HOME/.cache/erlvlm/answers (an XDG_CACHE_HOME that is not
// an absolute path is ignored, as the XDG spec says). Throws Error when neither can be used.
std::string default_store_dir();

struct ExportOptions {
  std::string task;  // only entries for this task description ("" = all; they must agree)
  int frames = 0;    // only lines of this many frames (0 = all; they must agree, as the reward
                     // module's loader requires one segment length)
  bool overwrite = false;
};
struct ExportSummary {
  int entries = 0;   // store entries read
  int ratings = 0;   // lines written (a multi-frame entry gives one line per transition)
  int skipped = 0;   // entries of another task
  int other_length = 0;  // lines left out by ExportOptions::frames
};
// Writes the foundation's rating-dataset folder: out/ratings.jsonl, out/images/*.png and
// out/dataset.yaml (num_ratings, rating_labels, task_description). A multi-frame entry rated per
// transition becomes one line per transition, with that transition's two frames and action.
// Throws Error when the lines would not share one length (choose one with `frames`) or there is
// nothing to export.
ExportSummary export_dataset(const std::string& store_dir, const std::string& out_dir,
                             const ExportOptions& options = {});

}  // namespace erlvlm::teacher
