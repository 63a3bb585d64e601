#pragma once
// A local VLM server for the teacher tests and benchmarks: an httplib::Server on 127.0.0.1 (an
// ephemeral port) that records every request and answers through a programmable handler in the
// real Gemini or OpenAI wire format.
#include <httplib.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

namespace erlvlm::teacher::testing {

struct Recorded {
  std::string path;
  std::map<std::string, std::string> headers;  // lower-case names
  nlohmann::json body;
  bool has_image = false;  // stage 1 (analysis) carries the image
};

struct Reply {
  int status = 200;
  std::string body;
  std::map<std::string, std::string> headers;
  double delay_s = 0;
  bool hang = false;  // never answers (until the server stops)
  // Hostile or broken servers: the status and headers go out at once, then the body
  double trickle_s = 0;  // one byte every trickle_s seconds
  bool endless = false;  // chunked, never ending (blanks)
  int close_after = -1;  // only its first close_after bytes, then the connection is closed
};

inline Reply json_reply(const nlohmann::json& j, int status = 200) {
  Reply r;
  r.status = status;
  r.body = j.dump();
  return r;
}

// Gemini bodies.
// thoughts >= 0: a thinking model's usage block (thoughtsTokenCount, not in candidatesTokenCount).
inline Reply gemini_text(const std::string& text, const std::string& finish = "STOP", int thoughts = -1) {
  nlohmann::json usage = {{"promptTokenCount", 300}, {"candidatesTokenCount", 7}, {"totalTokenCount", 307}};
  if (thoughts >= 0) {
    usage["thoughtsTokenCount"] = thoughts;
    usage["totalTokenCount"] = 307 + thoughts;
  }
  return json_reply({{"candidates", {{{"content", {{"role", "model"}, {"parts", {{{"text", text}}}}}},
                                      {"finishReason", finish}, {"index", 0}}}},
                     {"usageMetadata", usage}});
}
inline Reply gemini_error(int code, const std::string& status, const std::string& message,
                          const std::string& retry_delay = "", const std::string& quota_id = "") {
  nlohmann::json details = nlohmann::json::array();
  if (!quota_id.empty())
    details.push_back({{"@type", "type.googleapis.com/google.rpc.QuotaFailure"},
                       {"violations", {{{"quotaId", quota_id}}}}});
  if (!retry_delay.empty())
    details.push_back({{"@type", "type.googleapis.com/google.rpc.RetryInfo"}, {"retryDelay", retry_delay}});
  return json_reply({{"error", {{"code", code}, {"message", message}, {"status", status}, {"details", details}}}},
                    code);
}
// OpenAI bodies.
// reasoning >= 0: a reasoning model's usage block (completion_tokens includes the reasoning).
inline Reply openai_text(const std::string& text, const std::string& finish = "stop", int reasoning = -1) {
  nlohmann::json usage = {{"prompt_tokens", 250}, {"completion_tokens", 5}, {"total_tokens", 255}};
  if (reasoning >= 0) {
    usage["completion_tokens"] = 5 + reasoning;
    usage["total_tokens"] = 255 + reasoning;
    usage["completion_tokens_details"] = {{"reasoning_tokens", reasoning}};
  }
  return json_reply({{"id", "x"}, {"object", "chat.completion"},
                     {"choices", {{{"index", 0}, {"message", {{"role", "assistant"}, {"content", text}}},
                                   {"finish_reason", finish}}}},
                     {"usage", usage}});
}
// param: the refused request field OpenAI names in error.param ("" = null).
inline Reply openai_error(int code, const std::string& message, const std::string& err_code = "",
                          const std::string& param = "") {
  nlohmann::json p = param.empty() ? nlohmann::json(nullptr) : nlohmann::json(param);
  return json_reply({{"error", {{"message", message}, {"type", "invalid_request_error"}, {"param", p},
                                {"code", err_code}}}},
                    code);
}

class FakeVlm {
 public:
  using Handler = std::function<Reply(const Recorded&, int index)>;

  explicit FakeVlm(Handler handler) : handler_(std::move(handler)) {
    server_.new_task_queue = [] { return new httplib::ThreadPool(32); };
    server_.set_tcp_nodelay(true);
    server_.set_keep_alive_max_count(1000);
    server_.Post(".*", [this](const httplib::Request& req, httplib::Response& res) { serve(req, res); });
    port_ = server_.bind_to_any_port("127.0.0.1");
    thread_ = std::thread([this] { server_.listen_after_bind(); });
    while (!server_.is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ~FakeVlm() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stopping_ = true;
    }
    cv_.notify_all();
    server_.stop();
    thread_.join();
  }

  std::string url() const { return "http://127.0.0.1:" + std::to_string(port_); }
  std::vector<Recorded> requests() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return requests_;
  }
  int count() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return static_cast<int>(requests_.size());
  }
  int max_in_flight() const { return max_in_flight_; }

 private:
  void serve(const httplib::Request& req, httplib::Response& res) {
    Recorded r;
    r.path = req.path;
    for (const auto& [k, v] : req.headers) {
      std::string l = k;
      for (auto& c : l) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
      r.headers[l] = v;
    }
    r.body = nlohmann::json::parse(req.body, nullptr, false);
    r.has_image = req.body.find("inlineData") != std::string::npos ||
                  req.body.find("image_url") != std::string::npos;
    int index;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      index = static_cast<int>(requests_.size());
      requests_.push_back(r);
    }
    int now = ++in_flight_;
    int prev = max_in_flight_.load();
    while (now > prev && !max_in_flight_.compare_exchange_weak(prev, now)) {
    }
    Reply reply = handler_(r, index);
    if (reply.hang) {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait_for(lock, std::chrono::seconds(5), [this] { return stopping_; });
    } else if (reply.delay_s > 0) {
      std::this_thread::sleep_for(std::chrono::duration<double>(reply.delay_s));
    }
    --in_flight_;
    res.status = reply.status;
    for (const auto& [k, v] : reply.headers) res.set_header(k, v);
    if (reply.endless) {
      res.set_chunked_content_provider("application/json", [this](size_t, httplib::DataSink& sink) {
        // Paced, so that a client without a cap fills its memory slowly enough to fail a test.
        static const std::string chunk(64 << 10, ' ');
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
        return !stopping() && sink.write(chunk.data(), chunk.size());
      });
    } else if (reply.trickle_s > 0 || reply.close_after >= 0) {
      // Returning false mid-body makes httplib drop the connection.
      size_t end = reply.close_after >= 0 ? std::min<size_t>(reply.close_after, reply.body.size()) : reply.body.size();
      res.set_content_provider(
          reply.body.size(), "application/json",
          [this, body = reply.body, end, trickle = reply.trickle_s](size_t offset, size_t, httplib::DataSink& sink) {
            if (offset >= end || stopping()) return false;
            if (trickle <= 0) return sink.write(body.data() + offset, end - offset);
            std::unique_lock<std::mutex> lock(mutex_);
            if (cv_.wait_for(lock, std::chrono::duration<double>(trickle), [this] { return stopping_; })) return false;
            lock.unlock();
            return sink.write(body.data() + offset, 1);
          });
    } else {
      res.set_content(reply.body, "application/json");
    }
  }

  bool stopping() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return stopping_;
  }

  Handler handler_;
  httplib::Server server_;
  int port_ = 0;
  std::thread thread_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  bool stopping_ = false;
  std::vector<Recorded> requests_;
  std::atomic<int> in_flight_{0}, max_in_flight_{0};
};

}  // namespace erlvlm::teacher::testing
