#pragma once
// Teachers: where the feedback comes from. A Teacher rates segments of a trajectory (one or more
// frames, optionally the actions between them) for a task description on an n-level scale, or
// compares two segments (the RL-VLM-F baseline). Implementations: "synthetic" (ground truth plus a
// noise model; offline, the default), "gemini" (REST generateContent) and "openai" (any
// OpenAI-compatible /v1/chat/completions server). Every setting comes from erlvlm::Config keys
// declared by teacher_config_schema().
//
// A failure is never a rating: an answer either carries a rating or a typed failure, and a failed
// segment must not enter the rating dataset.
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "erlvlm/core/config.h"
#include "erlvlm/core/image.h"

namespace erlvlm::teacher {

// A piece of trajectory to rate. Ground truth is optional: the synthetic teacher needs it; the
// VLM teachers ignore it (it is used for accuracy figures only).
struct Segment {
  std::vector<Image> frames;         // one or more
  std::vector<std::string> actions;  // optional, frames.size() - 1 names for multi-frame segments
  std::vector<double> progress;      // optional, per frame, in [0, 1]
  std::vector<bool> success;         // optional, per frame
  std::optional<double> env_return;  // optional, the segment's environment return
};

enum class Failure {
  None,
  Transport,     // connection refused / reset / closed mid-response / TLS error
  Timeout,       // silent past teacher.timeout_s, or not done within teacher.request_deadline_s
  RateLimited,   // 429 after every retry, a per-day quota, or a wait longer than allowed
  ServerError,   // 5xx after every retry
  BadRequest,    // 400 / 404: the request itself is wrong (model name, field)
  Auth,          // 401 / 403: every key refused
  Blocked,       // safety block, refusal, content filter
  Empty,         // an answer with no text
  Truncated,     // the answer was cut off (max tokens)
  Malformed,     // a response body that is not the expected JSON
  TooLarge,      // a response over teacher.max_response_bytes or an answer over max_answer_bytes
  OutOfScale,    // the text names no label of the scale (or the wrong number of them)
  Budget,        // refused: the query budget is spent
  NoGroundTruth, // synthetic teacher: the segment carries no progress/success/return
};
const char* failure_name(Failure f);

// One request/response stage of the protocol ("analysis", then "rating").
struct StageRecord {
  std::string name;
  std::string model;
  std::string text;  // raw answer text (an excerpt when it was over teacher.max_answer_bytes)
  double latency_s = 0;
  int64_t input_tokens = 0;
  int64_t output_tokens = 0;     // every generated token, reasoning_tokens included
  int64_t reasoning_tokens = 0;  // of those, the model's thinking (OpenAI reasoning, Gemini thoughts)
  int attempts = 0;  // HTTP requests made for this stage
  // The generation fields the last request carried, as JSON (e.g. {"max_completion_tokens":
  // 1024,"seed":0}): what the server was sent after any field it refused was dropped or renamed.
  std::string sent;
};

// What every answer carries, rated or failed.
struct Answer {
  Failure failure = Failure::None;
  std::string error;                 // one line, why it failed (never contains a key)
  std::vector<StageRecord> stages;
  double latency_s = 0;              // wall time of the whole query
  int64_t input_tokens = 0, output_tokens = 0, reasoning_tokens = 0;  // sums over the stages
  bool cached = false;               // served from the answer store: no request, no cost
  bool counted_against_budget = false;
  std::string key;                   // the store key (content hash), empty for synthetic
  const std::string& analysis() const;  // text of the first stage ("" if none)
};

struct RatingAnswer : Answer {
  std::optional<int> rating;         // 0 = worst .. n-1; empty on failure
  std::vector<int> transition_ratings;  // multi-frame segments: one per transition (rating = last)
  std::string label;                 // the label of `rating`
  bool ok() const { return failure == Failure::None && rating.has_value(); }
};

// Preference between two segments: 0 = the first is better, 1 = the second, -1 = unsure / no
// difference (an answer, not a failure; the preference model discards it).
struct PreferenceAnswer : Answer {
  std::optional<int> preference;
  bool ok() const { return failure == Failure::None && preference.has_value(); }
};

struct TeacherStats {
  int64_t queries = 0;         // rate/compare items asked
  int64_t cache_hits = 0;
  int64_t requests = 0;        // HTTP requests sent (including retries)
  int64_t retries = 0;
  int64_t budget_used = 0;
  // Tokens of the requests sent (answers from the store cost none); output includes reasoning.
  int64_t input_tokens = 0, output_tokens = 0, reasoning_tokens = 0;
  std::map<std::string, int64_t> failures;  // by failure_name
};

class Teacher {
 public:
  virtual ~Teacher() = default;
  // Rates every segment; the answers are in the same order. Never throws for a failed segment
  // (it becomes a failed answer); throws erlvlm::Error only for misuse.
  virtual std::vector<RatingAnswer> rate(const std::vector<Segment>& segments) = 0;
  // Compares first[i] with second[i].
  virtual std::vector<PreferenceAnswer> compare(const std::vector<Segment>& first,
                                                const std::vector<Segment>& second) = 0;
  // "kind:model", e.g. "gemini:gemini-2.5-flash" (the rating model), "synthetic:progress".
  virtual std::string name() const = 0;
  virtual TeacherStats stats() const = 0;
  // A resumed run restores the number of queries already spent against teacher.budget.
  virtual void restore_budget_used(int64_t used) { (void)used; }
  // Called after each answer of a rate/compare call with (answers done, total); from worker
  // threads, one at a time. For progress lines; keep it cheap.
  using ProgressFn = std::function<void(size_t done, size_t total)>;
  void set_progress(ProgressFn fn) { progress_ = std::move(fn); }
  const std::vector<std::string>& labels() const { return labels_; }
  int num_ratings() const { return static_cast<int>(labels_.size()); }
  const std::string& task_description() const { return task_; }

 protected:
  std::vector<std::string> labels_;
  std::string task_;
  ProgressFn progress_;
};

// Every key a teacher reads: teacher.* plus the shared num_ratings, rating_labels and
// task_description.
ConfigSchema teacher_config_schema();

// The paper's label sets by scale size (position = rating): 2 {Bad, Good}, 3 {Bad, Average,
// Good}, 4 {Very Bad, Bad, Good, Very Good}, 5 {Very Bad, Bad, Average, Good, Very Good}.
std::vector<std::string> default_labels(int num_ratings);
// The labels a config asks for: rating_labels when set (must have num_ratings entries), else
// default_labels(num_ratings). Throws Error on a mismatch.
std::vector<std::string> resolve_labels(const Config& config);

// Builds the teacher named by teacher.kind. Checks everything it can before any work starts (a
// missing API key, a bad template placeholder, a confusion matrix of the wrong size) and throws
// erlvlm::Error with one line naming the key.
std::unique_ptr<Teacher> make_teacher(const Config& config);

}  // namespace erlvlm::teacher
