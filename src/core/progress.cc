#include "erlvlm/core/progress.h"

#include <unistd.h>

#include <cstdio>

namespace erlvlm {
namespace {
std::string format_seconds(double s) {
  char buf[32];
  if (s < 0 || s > 1e7) return "?";
  int t = static_cast<int>(s + 0.5);
  if (t >= 3600)
    std::snprintf(buf, sizeof buf, "%dh%02dm", t / 3600, (t / 60) % 60);
  else
    std::snprintf(buf, sizeof buf, "%dm%02ds", t / 60, t % 60);
  return buf;
}
}  // namespace

Progress::Progress(std::string label, int64_t total, bool enabled, int64_t first)
    : label_(std::move(label)),
      total_(total),
      first_(first),
      enabled_(enabled),
      is_tty_(isatty(STDERR_FILENO) != 0),
      start_(std::chrono::steady_clock::now()),
      last_print_(start_) {}

void Progress::update(int64_t done, const std::string& status) {
  if (!enabled_) return;
  auto now = std::chrono::steady_clock::now();
  double since_print = std::chrono::duration<double>(now - last_print_).count();
  // Redraw a terminal at most 10 times a second; write a log line every 10 s.
  if (since_print < (is_tty_ ? 0.1 : 10.0) && done < total_) return;
  last_print_ = now;
  double elapsed = std::chrono::duration<double>(now - start_).count();
  double rate = elapsed > 0 ? static_cast<double>(done - first_) / elapsed : 0;
  double eta = rate > 0 ? (total_ - done) / rate : -1;
  std::fprintf(stderr, "%s%s %lld/%lld (%.1f/s, ETA %s) %s%s", is_tty_ ? "\r\033[K" : "",
               label_.c_str(), static_cast<long long>(done), static_cast<long long>(total_), rate,
               format_seconds(eta).c_str(), status.c_str(), is_tty_ ? "" : "\n");
  std::fflush(stderr);
}

void Progress::finish(const std::string& status) {
  if (!enabled_) return;
  double elapsed =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  std::fprintf(stderr, "%s%s done in %s %s\n", is_tty_ ? "\r\033[K" : "", label_.c_str(),
               format_seconds(elapsed).c_str(), status.c_str());
}

}  // namespace erlvlm
