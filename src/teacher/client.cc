// The HTTP pieces of the VLM teachers: retry policy, pacing, budget, API keys, and the
// StageClient that sends one stage of the protocol with all of them.
#include "erlvlm/teacher/client.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <thread>

#include "erlvlm/core/error.h"
#include "internal.h"
#include "stage_client.h"

namespace erlvlm::teacher {

using Clock = std::chrono::steady_clock;

double RetryPolicy::backoff(int attempt, std::mt19937_64& rng) const {
  double cap = std::min(max_s, base_s * std::pow(2.0, attempt));
  return cap * std::uniform_real_distribution<double>(0.5, 1.0)(rng);
}

double RetryPolicy::after_hint(double hint_s, std::mt19937_64& rng) const {
  return hint_s + std::uniform_real_distribution<double>(0.0, hint_jitter_s)(rng);
}

RateLimiter::RateLimiter(double rpm, double burst)
    : rate_per_s_(rpm / 60.0), burst_(std::max(1.0, burst)), tokens_(std::max(1.0, burst)),
      last_(Clock::now()) {}

void RateLimiter::acquire() {
  if (rate_per_s_ <= 0) return;
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    auto now = Clock::now();
    tokens_ = std::min(burst_, tokens_ + std::chrono::duration<double>(now - last_).count() *
                                             rate_per_s_);
    last_ = now;
    if (tokens_ >= 1.0) {
      tokens_ -= 1.0;
      return;
    }
    // Sleep holding the lock: callers queue in order, each waits its turn.
    std::this_thread::sleep_for(std::chrono::duration<double>((1.0 - tokens_) / rate_per_s_));
  }
}

bool Budget::try_take() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (limit_ > 0 && used_ >= limit_) return false;
  ++used_;
  return true;
}
int64_t Budget::used() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return used_;
}
void Budget::set_used(int64_t used) {
  std::lock_guard<std::mutex> lock(mutex_);
  used_ = used;
}

KeyPool::KeyPool(std::vector<std::string> keys)
    : keys_(std::move(keys)), free_at_(keys_.size(), Clock::now()), disabled_(keys_.size()) {}

int KeyPool::acquire() {
  for (;;) {
    std::unique_lock<std::mutex> lock(mutex_);
    int best = -1;
    // Round-robin among the keys free now; otherwise the one free soonest.
    for (size_t k = 0; k < keys_.size(); ++k) {
      size_t i = (next_ + k) % keys_.size();
      if (disabled_[i]) continue;
      if (best < 0 || free_at_[i] < free_at_[best]) best = static_cast<int>(i);
      if (free_at_[i] <= Clock::now()) { best = static_cast<int>(i); break; }
    }
    if (best < 0) return -1;
    auto wait = free_at_[best] - Clock::now();
    if (wait <= Clock::duration::zero()) {
      next_ = (best + 1) % keys_.size();
      return best;
    }
    lock.unlock();
    std::this_thread::sleep_for(wait);
  }
}

void KeyPool::cooldown(int index, double seconds) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto until = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                  std::chrono::duration<double>(seconds));
  free_at_[index] = std::max(free_at_[index], until);
}

void KeyPool::disable(int index) {
  std::lock_guard<std::mutex> lock(mutex_);
  disabled_[index] = true;
}

std::string KeyPool::redact(std::string text) const {
  for (const auto& k : keys_) {
    if (k.size() < kMinSecretLength) continue;
    size_t pos = 0;
    while ((pos = text.find(k, pos)) != std::string::npos) {
      text.replace(pos, k.size(), "[redacted]");
      pos += 10;
    }
  }
  return text;
}

bool KeyPool::appears_in(const std::string& text) const {
  for (const auto& k : keys_)
    if (k.size() >= kMinSecretLength && text.find(k) != std::string::npos) return true;
  return false;
}

std::vector<std::string> keys_from_env(const std::string& names) {
  std::vector<std::string> keys;
  auto split = [](const std::string& s) {
    std::vector<std::string> out;
    size_t start = 0;
    while (start <= s.size()) {
      size_t comma = s.find(',', start);
      if (comma == std::string::npos) comma = s.size();
      std::string item = s.substr(start, comma - start);
      item.erase(0, item.find_first_not_of(" \t"));
      item.erase(item.find_last_not_of(" \t\r\n") + 1);
      if (!item.empty()) out.push_back(item);
      start = comma + 1;
    }
    return out;
  };
  for (const auto& name : split(names)) {
    const char* v = std::getenv(name.c_str());
    if (!v) continue;
    for (auto& k : split(v)) keys.push_back(std::move(k));
  }
  return keys;
}

std::string base64_encode(const std::vector<uint8_t>& bytes) {
  static const char* tbl = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 2 < bytes.size(); i += 3) {
    uint32_t v = (bytes[i] << 16) | (bytes[i + 1] << 8) | bytes[i + 2];
    out += tbl[v >> 18];
    out += tbl[(v >> 12) & 63];
    out += tbl[(v >> 6) & 63];
    out += tbl[v & 63];
  }
  if (i < bytes.size()) {
    uint32_t v = bytes[i] << 16;
    if (i + 1 < bytes.size()) v |= bytes[i + 1] << 8;
    out += tbl[v >> 18];
    out += tbl[(v >> 12) & 63];
    out += i + 1 < bytes.size() ? tbl[(v >> 6) & 63] : '=';
    out += '=';
  }
  return out;
}

BaseUrl parse_base_url(const std::string& url, const std::string& origin) {
  size_t scheme_end = url.find("://");
  if (scheme_end == std::string::npos || (url.compare(0, scheme_end, "http") != 0 &&
                                          url.compare(0, scheme_end, "https") != 0))
    throw Error(origin + ": base URL '" + url + "' must start with http:// or https://");
  size_t path_start = url.find('/', scheme_end + 3);
  BaseUrl b;
  b.scheme_host_port = url.substr(0, path_start);
  if (b.scheme_host_port.size() <= scheme_end + 3)
    throw Error(origin + ": base URL '" + url + "' has no host");
  if (path_start != std::string::npos) b.path = url.substr(path_start);
  while (!b.path.empty() && b.path.back() == '/') b.path.pop_back();
  return b;
}

std::string max_tokens_field(const std::string& setting, const BaseUrl& base) {
  if (setting != "auto") return setting;
  std::string host = base.scheme_host_port.substr(base.scheme_host_port.find("://") + 3);
  host = host.substr(0, host.find(':'));
  for (auto& c : host) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return host == "api.openai.com" ? "max_completion_tokens" : "max_tokens";
}

namespace {

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// What logs, errors and the store keep of a text too long to keep whole.
std::string excerpt(const std::string& text, size_t max = 2000) {
  if (text.size() <= max) return text;
  return text.substr(0, max) + "... [" + std::to_string(text.size()) + " bytes]";
}

// An error text from a server, made one line.
std::string one_line(std::string text) {
  for (auto& c : text)
    if (c == '\n' || c == '\r' || c == '\t') c = ' ';
  return text;
}

// Stops a client when its request is not over by the deadline: stop() shuts the socket down, so
// the read in progress fails. The read timeout alone lets a server that trickles its answer (or
// its headers) hold a request for ever.
class DeadlineGuard {
 public:
  DeadlineGuard(httplib::Client& client, double seconds)
      : thread_([this, &client, seconds] {
          std::unique_lock<std::mutex> lock(mutex_);
          if (!cv_.wait_for(lock, std::chrono::duration<double>(seconds), [this] { return done_; })) {
            fired_ = true;
            client.stop();
          }
        }) {}
  ~DeadlineGuard() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      done_ = true;
    }
    cv_.notify_one();
    thread_.join();
  }
  bool fired() {
    std::lock_guard<std::mutex> lock(mutex_);
    return fired_;
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  bool done_ = false, fired_ = false;
  std::thread thread_;  // declared last: it starts once the fields above exist
};

}  // namespace

// One HTTP exchange as call() sees it.
struct StageClient::Exchange {
  int status = 0;  // 0: no response (see error)
  wire::Headers headers;  // lower-case names
  std::string body;
  httplib::Error error = httplib::Error::Success;
  bool too_large = false;      // the body passed teacher.max_response_bytes: cut off
  bool past_deadline = false;  // stopped at teacher.request_deadline_s
  double silent_s = 0;         // on failure: time since the server last sent anything
};

StageClient::StageClient(ClientSettings settings, std::unique_ptr<wire::WireFormat> wire,
                         std::vector<std::string> keys)
    : s_(std::move(settings)), wire_(std::move(wire)), keys_(std::move(keys)), limiter_(s_.requests_per_minute) {}

wire::StageReply StageClient::call(Connection& c, wire::StageRequest req, StageRecord& rec) {
  bool raised = false;  // a cut-off answer is asked once more with twice the token cap
  rec.model = req.model;
  auto start = Clock::now();
  wire::StageReply reply;
  const std::string path = wire_->path(s_.base.path, req.model);
  for (int attempt = 0;; ++attempt) {
    limiter_.acquire();
    int k = keys_.size() ? keys_.acquire() : -2;
    if (k == -1) {
      std::string last = reply.error;
      bool quota = reply.failure == Failure::RateLimited;
      reply = {};
      reply.failure = quota ? Failure::RateLimited : Failure::Auth;
      reply.error = "every API key was refused or has run out of quota" +
                    (last.empty() ? std::string() : " (last: " + last + ")");
      break;
    }
    req.fields = fields(req.model);
    httplib::Headers headers;
    for (const auto& [h, v] : wire_->auth(k >= 0 ? keys_.key(k) : "")) headers.emplace(h, v);
    nlohmann::json body = wire_->body(req);
    rec.sent = wire::settings_sent(body).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
    Exchange x = post(c, path, std::move(headers), body.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace));
    ++rec.attempts;
    ++requests_;
    if (attempt > 0) ++retries_;
    int status = x.status;
    if (status == 0) {
      reply = transport_failure(x);
      c.http = connect();  // a fresh connection after a transport failure
    } else {
      reply = wire_->parse(status, x.headers, x.body);
      vet_answer(reply);
    }
    reply.error = one_line(keys_.redact(reply.error));
    rec.input_tokens += reply.input_tokens;
    rec.output_tokens += reply.output_tokens;
    rec.reasoning_tokens += reply.reasoning_tokens;
    rec.text = reply.text;
    if (reply.failure == Failure::None) break;
    if (reply.failure == Failure::Truncated && !raised) {
      raised = true;
      req.max_tokens *= 2;
      continue;
    }
    if (reply.failure == Failure::BadRequest && !reply.refused.empty()) {
      std::string why;
      if (adapt(req.model, req.fields, reply.refused, why)) {
        --attempt;  // not a retry: the same request in the form this server takes
        continue;
      }
      if (!why.empty()) reply.error += " (" + why + ")";
    }
    if ((reply.key_invalid || reply.key_exhausted) && k >= 0) {
      keys_.disable(k);
      if (reply.key_exhausted) reply.failure = Failure::RateLimited;
      if (attempt < s_.retry.max_retries) continue;  // the next key, if any
      break;
    }
    if (!reply.retryable || attempt >= s_.retry.max_retries) break;
    double wait;
    if (reply.retry_after_s >= 0) {
      if (reply.retry_after_s > s_.retry.max_hint_s) {
        reply.error += " (server asks to wait " + std::to_string(static_cast<int>(reply.retry_after_s)) +
                       " s, more than teacher.max_retry_wait_s)";
        break;
      }
      wait = s_.retry.after_hint(reply.retry_after_s, c.rng);
    } else {
      wait = s_.retry.backoff(attempt, c.rng);
    }
    if (status == 429 && k >= 0) keys_.cooldown(k, wait);  // acquire() waits it out, or takes another key
    else std::this_thread::sleep_for(std::chrono::duration<double>(wait));
  }
  if (reply.failure != Failure::None && rec.attempts > 1)
    reply.error += " (after " + std::to_string(rec.attempts) + " attempts)";
  rec.latency_s = seconds_since(start);
  return reply;
}

wire::Fields StageClient::fields(const std::string& model) {
  std::lock_guard<std::mutex> lock(fields_mutex_);
  auto it = fields_.find(model);
  return it == fields_.end() ? s_.fields : it->second;
}

// A field the server refused for `model`, given the fields the refused request carried: true
// when the request should go again (in the new form, or in the one another worker found); false
// with `why` when the field is not to be changed. Each field changes at most once, so a server
// that refuses every form ends in a failure, not a loop.
bool StageClient::adapt(const std::string& model, const wire::Fields& sent, const std::string& refused,
                        std::string& why) {
  std::lock_guard<std::mutex> lock(fields_mutex_);
  wire::Fields& f = fields_.try_emplace(model, s_.fields).first->second;
  if (f != sent) return true;
  std::string change;
  if (refused == "max_tokens" || refused == "max_completion_tokens") {
    if (refused != f.max_tokens) return false;
    if (f.max_tokens_renamed) {
      why = "the server refuses both max_tokens and max_completion_tokens";
      return false;
    }
    if (!s_.rename_max_tokens) {
      why = "teacher.max_tokens_field=" + f.max_tokens + " is sent as set; auto renames it";
      return false;
    }
    f.max_tokens = refused == "max_tokens" ? "max_completion_tokens" : "max_tokens";
    f.max_tokens_renamed = true;
    change = "sending " + f.max_tokens + " instead";
  } else if (refused == "temperature" && f.temperature) {
    f.temperature = false;
    change = "sending no temperature (the model's default)";
  } else if (refused == "seed" && f.seed) {
    f.seed = false;
    change = "sending no seed";
  } else if (refused == wire::kConstraintField && f.constrained) {
    if (!s_.drop_constraint) {
      why = "teacher.constrained_output is sent as set; auto drops it";
      return false;
    }
    f.constrained = false;
    change = "asking for the rating as free text";
  } else {
    if (refused == "reasoning_effort") why = "teacher.reasoning_effort is sent as set";
    return false;
  }
  std::fprintf(stderr, "erlvlm: teacher: %s refuses %s for %s; %s for the rest of the run\n",
               s_.base.scheme_host_port.c_str(), refused.c_str(), model.c_str(), change.c_str());
  return true;
}

// One POST, bounded: the body is read up to teacher.max_response_bytes (then the transfer is
// cancelled), and the whole request is stopped at teacher.request_deadline_s.
StageClient::Exchange StageClient::post(Connection& c, const std::string& path, httplib::Headers headers,
                                        std::string body) const {
  Exchange x;
  httplib::Request req;
  req.method = "POST";
  req.path = path;
  req.headers = std::move(headers);
  req.headers.emplace("Content-Type", "application/json");
  req.body = std::move(body);
  auto last_heard = Clock::now();
  req.response_handler = [&](const httplib::Response&) {
    last_heard = Clock::now();
    return true;
  };
  req.content_receiver = [&](const char* data, size_t n, uint64_t, uint64_t) {
    last_heard = Clock::now();
    if (x.body.size() + n > s_.max_response_bytes) {
      x.too_large = true;
      return false;
    }
    x.body.append(data, n);
    return true;
  };
  httplib::Result res = [&] {
    DeadlineGuard guard(*c.http, s_.deadline_s);
    httplib::Result r = c.http->send(req);
    x.past_deadline = !r && guard.fired();
    return r;
  }();
  if (!res) {
    x.error = res.error();
    x.silent_s = seconds_since(last_heard);
    return x;
  }
  x.status = res->status;
  for (const auto& [h, v] : res->headers) {
    std::string l = h;
    for (auto& ch : l) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
    x.headers[l] = v;
  }
  return x;
}

// A request that got no (whole) response. httplib reports a read timeout and a connection
// closed mid-response alike (Error::Read); the silence before it tells them apart.
wire::StageReply StageClient::transport_failure(const Exchange& x) const {
  wire::StageReply r;
  r.retryable = true;
  const std::string where = s_.base.scheme_host_port + ": ";
  if (x.too_large) {
    r.failure = Failure::TooLarge;
    r.retryable = false;
    r.error = where + "response body over teacher.max_response_bytes=" + std::to_string(s_.max_response_bytes) +
              " (cut off)";
  } else if (x.past_deadline) {
    r.failure = Failure::Timeout;
    r.error = where + "no complete answer within teacher.request_deadline_s=" + format_number(s_.deadline_s);
  } else if (x.error == httplib::Error::Read && x.silent_s >= 0.9 * s_.timeout_s) {
    r.failure = Failure::Timeout;
    r.error = where + "no answer within teacher.timeout_s=" + format_number(s_.timeout_s);
  } else if (x.error == httplib::Error::ConnectionTimeout) {
    r.failure = Failure::Timeout;
    r.error = where + "no connection within teacher.connect_timeout_s=" + format_number(s_.connect_timeout_s);
  } else {
    r.failure = Failure::Transport;
    r.error = where + httplib::to_string(x.error) +
              (x.error == httplib::Error::Read ? " (connection closed before the response was complete)"
               : x.error == httplib::Error::Connection
                   ? " (cannot connect: is the server running, is teacher.base_url right?)"
                   : "");
  }
  return r;
}

// An answer is never edited: one too long to use, or one that holds an API key (a proxy
// echoing it), becomes a failure, and only then is its text cut and redacted for the logs.
void StageClient::vet_answer(wire::StageReply& reply) const {
  if (reply.failure == Failure::None) {
    if (reply.text.size() > s_.max_answer_bytes) {
      reply.failure = Failure::TooLarge;
      reply.error = "answer of " + std::to_string(reply.text.size()) +
                    " bytes, over teacher.max_answer_bytes=" + std::to_string(s_.max_answer_bytes);
    } else if (keys_.appears_in(reply.text)) {
      reply.failure = Failure::Malformed;
      reply.error = "the answer holds the API key (a proxy echoing it?); not used";
    } else {
      return;
    }
    reply.retryable = false;
  }
  reply.text = excerpt(keys_.redact(reply.text));
}

std::unique_ptr<httplib::Client> StageClient::connect() const {
  auto c = std::make_unique<httplib::Client>(s_.base.scheme_host_port);
  auto set = [](double s, time_t& sec, time_t& usec) {
    sec = static_cast<time_t>(s);
    usec = static_cast<time_t>((s - static_cast<double>(sec)) * 1e6);
  };
  time_t s, us;
  set(s_.connect_timeout_s, s, us);
  c->set_connection_timeout(s, us);
  set(s_.timeout_s, s, us);
  c->set_read_timeout(s, us);
  c->set_write_timeout(s, us);
  if (!s_.ca_cert_file.empty()) c->set_ca_cert_path(s_.ca_cert_file);
  c->set_keep_alive(true);
  c->set_tcp_nodelay(true);  // else Nagle and delayed ACK hold each small request back (bench_teacher)
  return c;
}

}  // namespace erlvlm::teacher
