#pragma once
// Pieces of the HTTP teachers that are useful on their own (and are tested on their own):
// the retry policy, the client-side request-rate limiter, the query budget and the API key pool.
#include <chrono>
#include <cstdint>
#include <mutex>
#include <random>
#include <string>
#include <vector>

namespace erlvlm::teacher {

// Truncated exponential backoff with jitter: wait min(max, base * 2^attempt) * U(0.5, 1); a
// server's retry hint replaces it (hint + U(0, jitter_s)). A hint above max_hint_s is not waited
// for: the query fails as rate-limited.
struct RetryPolicy {
  int max_retries = 4;         // retries after the first attempt
  double base_s = 1.0;
  double max_s = 60.0;
  double hint_jitter_s = 1.0;
  double max_hint_s = 120.0;
  double backoff(int attempt, std::mt19937_64& rng) const;
  double after_hint(double hint_s, std::mt19937_64& rng) const;
};

// Client-side requests-per-minute limit, shared by every worker and key (quotas are counted per
// project, not per key): a token bucket of `rpm` tokens refilled at rpm/60 per second, with a
// burst of at most `burst` requests (default 1: evenly spaced). rpm <= 0: unlimited.
class RateLimiter {
 public:
  explicit RateLimiter(double rpm, double burst = 1);
  void acquire();  // blocks until a request may go
 private:
  double rate_per_s_, burst_, tokens_;
  std::chrono::steady_clock::time_point last_;
  std::mutex mutex_;
};

// A count of queries; try_take() refuses once `limit` were taken. limit <= 0: unlimited.
class Budget {
 public:
  explicit Budget(int64_t limit) : limit_(limit) {}
  bool try_take();
  int64_t used() const;
  void set_used(int64_t used);  // resume a run
  int64_t limit() const { return limit_; }
 private:
  int64_t limit_, used_ = 0;
  mutable std::mutex mutex_;
};

// API keys, rotated: acquire() gives the key that is free soonest (waiting out its cooldown);
// a 429 puts a key on cooldown, a 401/403 or a per-day quota disables it for the run.
class KeyPool {
 public:
  explicit KeyPool(std::vector<std::string> keys);
  // Index of the key to use, or -1 when every key is disabled. An empty pool gives -1 too
  // (callers that allow no key check size()).
  int acquire();
  const std::string& key(int index) const { return keys_[index]; }
  void cooldown(int index, double seconds);
  void disable(int index);
  size_t size() const { return keys_.size(); }
  // Keys shorter than this are placeholders, not secrets (vLLM's "EMPTY"): redacting them would
  // rewrite ordinary words (key "o" turns "Good" into "G[redacted][redacted]d").
  static constexpr size_t kMinSecretLength = 8;
  // Replaces every occurrence of a key of at least kMinSecretLength characters with "[redacted]".
  // For texts a key could leak into (error messages, logs); never applied to an answer.
  std::string redact(std::string text) const;
  // True when `text` holds a key of at least kMinSecretLength characters.
  bool appears_in(const std::string& text) const;

 private:
  std::vector<std::string> keys_;
  std::vector<std::chrono::steady_clock::time_point> free_at_;
  std::vector<bool> disabled_;
  size_t next_ = 0;
  std::mutex mutex_;
};

// Reads API keys from environment variables: `names` is a comma-separated list of variable
// names; each variable may hold several keys separated by commas. Empty values are skipped.
std::vector<std::string> keys_from_env(const std::string& names);

std::string base64_encode(const std::vector<uint8_t>& bytes);

// "https://host:8080/v1" -> {"https://host:8080", "/v1"}. Throws Error on a malformed URL.
struct BaseUrl {
  std::string scheme_host_port;
  std::string path;  // no trailing '/'
};
BaseUrl parse_base_url(const std::string& url, const std::string& origin);

// The output cap's field for teacher.max_tokens_field=`setting`: the setting itself, or for
// "auto" max_completion_tokens at OpenAI's own endpoint (api.openai.com, where max_tokens is
// deprecated and refused by the reasoning models) and max_tokens elsewhere (llama.cpp reads only
// max_tokens).
std::string max_tokens_field(const std::string& setting, const BaseUrl& base);

}  // namespace erlvlm::teacher
