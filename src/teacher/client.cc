#include "erlvlm/teacher/client.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <thread>

#include "erlvlm/core/error.h"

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

}  // namespace erlvlm::teacher
