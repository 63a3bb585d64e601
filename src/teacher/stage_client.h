#pragma once
// The HTTP side of the VLM teachers (internal): one stage of the protocol as a POST, with
// retries and their waits, API key rotation, client-side pacing, bounded reads, and the request
// fields a server refuses dropped or renamed once for the rest of the run. Implemented in
// client.cc; the teacher (vlm_teacher.cc) only says what to ask.
#include <httplib.h>

#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <vector>

#include "erlvlm/teacher/client.h"
#include "wire.h"

namespace erlvlm::teacher {

struct ClientSettings {
  BaseUrl base;
  RetryPolicy retry;
  double timeout_s = 120, connect_timeout_s = 10, deadline_s = 600;
  size_t max_response_bytes = 8 << 20, max_answer_bytes = 128 << 10;
  std::string ca_cert_file;
  double requests_per_minute = 0;
  wire::Fields fields;             // what a request carries until a server refuses a field
  bool rename_max_tokens = false;  // teacher.max_tokens_field=auto
  bool drop_constraint = false;    // teacher.constrained_output=auto
};

// A worker's keep-alive connection and its backoff jitter.
struct Connection {
  std::unique_ptr<httplib::Client> http;
  std::mt19937_64 rng;
};

class StageClient {
 public:
  StageClient(ClientSettings settings, std::unique_ptr<wire::WireFormat> wire, std::vector<std::string> keys);

  // Sends one stage until it is answered, refused for good or out of retries. `rec` gets the
  // model, the answer text (an excerpt when unusable), tokens, attempts, latency and the
  // generation fields of the last request.
  wire::StageReply call(Connection& c, wire::StageRequest req, StageRecord& rec);
  std::unique_ptr<httplib::Client> connect() const;
  int64_t requests() const { return requests_; }
  int64_t retries() const { return retries_; }

 private:
  struct Exchange;
  Exchange post(Connection& c, const std::string& path, httplib::Headers headers, std::string body) const;
  wire::StageReply transport_failure(const Exchange& x) const;
  void vet_answer(wire::StageReply& reply) const;
  wire::Fields fields(const std::string& model);
  bool adapt(const std::string& model, const wire::Fields& sent, const std::string& refused, std::string& why);

  ClientSettings s_;
  std::unique_ptr<wire::WireFormat> wire_;
  KeyPool keys_;
  RateLimiter limiter_;
  std::mutex fields_mutex_;
  std::map<std::string, wire::Fields> fields_;  // per model, once a server refused a field
  std::atomic<int64_t> requests_{0}, retries_{0};
};

}  // namespace erlvlm::teacher
