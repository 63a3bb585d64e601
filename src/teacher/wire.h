#pragma once
// Wire formats of the HTTP teachers (internal). A WireFormat turns one stage of the protocol into
// a JSON request body and reads one HTTP response back into text, tokens and a typed failure.
// It does no I/O: the transport, retries, keys and pacing live in vlm_teacher.cc.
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

struct StageRequest {
  std::string model;
  std::string system;
  std::vector<Part> parts;
  double temperature = 0;
  int max_tokens = 1024;
  int seed = 0;
  Constraint constraint = Constraint::None;
  std::vector<std::string> choices;  // for OneOf / ListOf
  int list_size = 0;                 // for ListOf
};

struct StageReply {
  Failure failure = Failure::None;
  bool retryable = false;
  double retry_after_s = -1;  // a server's hint, < 0 when none
  bool key_invalid = false;   // 401/403: drop the key
  bool key_exhausted = false; // per-day quota / billing limit: drop the key
  bool constraint_rejected = false;  // 400 about the constrained-output fields
  std::string text;
  std::string error;
  int64_t input_tokens = 0, output_tokens = 0;
};

// Headers with lower-case names.
using Headers = std::map<std::string, std::string>;

class WireFormat {
 public:
  virtual ~WireFormat() = default;
  virtual std::string path(const std::string& prefix, const std::string& model) const = 0;
  virtual nlohmann::json body(const StageRequest& req, bool constrained) const = 0;
  // Authentication headers for `key` ("" = none).
  virtual Headers auth(const std::string& key) const = 0;
  virtual StageReply parse(int status, const Headers& headers, const std::string& body) const = 0;
};

struct GeminiOptions {
  std::string safety_threshold = "BLOCK_NONE";
  int thinking_budget = -1;  // < 0: not sent
};
std::unique_ptr<WireFormat> make_gemini_wire(const GeminiOptions& options);

// constrained_mode: json_schema | guided_choice | structured_outputs (the field set to use when a
// stage asks for constrained output).
std::unique_ptr<WireFormat> make_openai_wire(const std::string& constrained_mode);

// Shared by both formats: the HTTP status classes.
void classify_status(int status, StageReply& r);
// "47s", "45.8s", "Please retry in 47.43s." -> seconds; < 0 when none.
double parse_seconds(const std::string& text);

}  // namespace erlvlm::teacher::wire
