#pragma once
// Wire formats of the HTTP teachers (internal). A WireFormat turns one stage of the protocol into
// a JSON request body and reads one HTTP response back into text, tokens and a typed failure.
// It does no I/O: the transport, retries, keys and pacing live in the StageClient (client.cc).
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "erlvlm/teacher/teacher.h"

namespace erlvlm::teacher::wire {

struct Part {
  std::string text;                       // a text part, or
  const std::vector<uint8_t>* png = nullptr;  // a PNG image part
};

enum class Constraint { None, OneOf, ListOf };

// The optional request fields as a server takes them: all sent at first, and each dropped or
// renamed once when the server refuses it (StageClient). Per model.
struct Fields {
  std::string max_tokens = "max_tokens";  // openai: the output cap's name (or max_completion_tokens)
  bool max_tokens_renamed = false;        // renamed once already: the server refused the other name
  bool temperature = true;
  bool seed = true;
  bool constrained = true;                // the constrained-output fields of the rating stage
  bool operator==(const Fields& o) const {
    return max_tokens == o.max_tokens && max_tokens_renamed == o.max_tokens_renamed &&
           temperature == o.temperature && seed == o.seed && constrained == o.constrained;
  }
  bool operator!=(const Fields& o) const { return !(*this == o); }
};

struct StageRequest {
  std::string model;
  std::string system;
  std::vector<Part> parts;
  double temperature = 0;
  int max_tokens = 1024;
  int seed = 0;
  int thinking_budget = -1;       // gemini 2.5: < 0 = not sent
  std::string thinking_level;     // gemini 3: "" = not sent
  std::string reasoning_effort;   // openai: "" = not sent
  Constraint constraint = Constraint::None;
  std::vector<std::string> choices;  // for OneOf / ListOf
  int list_size = 0;                 // for ListOf
  Fields fields;
};

// Names StageReply::refused uses for a field a server refuses.
inline constexpr const char* kConstraintField = "constraint";  // any constrained-output field

struct StageReply {
  Failure failure = Failure::None;
  bool retryable = false;
  double retry_after_s = -1;  // a server's hint, < 0 when none
  bool key_invalid = false;   // 401/403: drop the key
  bool key_exhausted = false; // per-day quota / billing limit: drop the key
  // A 400 naming a request field the server does not take: "max_tokens",
  // "max_completion_tokens", "temperature", "seed", "reasoning_effort", kConstraintField, or
  // another field's name; "" when the 400 names none.
  std::string refused;
  std::string text;
  std::string error;
  int64_t input_tokens = 0, output_tokens = 0, reasoning_tokens = 0;
};

// Headers with lower-case names.
using Headers = std::map<std::string, std::string>;

class WireFormat {
 public:
  virtual ~WireFormat() = default;
  virtual std::string path(const std::string& prefix, const std::string& model) const = 0;
  virtual nlohmann::json body(const StageRequest& req) const = 0;
  // Authentication headers for `key` ("" = none).
  virtual Headers auth(const std::string& key) const = 0;
  virtual StageReply parse(int status, const Headers& headers, const std::string& body) const = 0;
};

struct GeminiOptions {
  std::string safety_threshold = "BLOCK_NONE";
};
std::unique_ptr<WireFormat> make_gemini_wire(const GeminiOptions& options);

// constrained_mode: json_schema | guided_choice | structured_outputs (the field set to use when a
// stage asks for constrained output).
std::unique_ptr<WireFormat> make_openai_wire(const std::string& constrained_mode);

// Shared by both formats: the HTTP status classes.
void classify_status(int status, StageReply& r);
// "47s", "45.8s", "Please retry in 47.43s." -> seconds; < 0 when none.
double parse_seconds(const std::string& text);
// A token count of a usage block; 0 when absent or not a number (a server's odd usage block
// must not fail an answer).
inline int64_t token_count(const nlohmann::json& usage, const char* key) {
  auto it = usage.find(key);
  return it != usage.end() && it->is_number() ? it->get<int64_t>() : 0;
}
// A request body without its content (messages, contents, system instruction, model): the
// generation fields, as StageRecord::sent keeps them.
nlohmann::json settings_sent(nlohmann::json body);

}  // namespace erlvlm::teacher::wire
