#pragma once
// A live progress line on stderr: redrawn in place on a terminal, printed at most every few
// seconds otherwise (logs, CI), and always at the end.
#include <chrono>
#include <cstdint>
#include <string>

namespace erlvlm {

class Progress {
 public:
  // `first`: the count already done when this process started (a resumed run's step), so that
  // the rate and ETA count only this process's work.
  Progress(std::string label, int64_t total, bool enabled = true, int64_t first = 0);
  // Shows `done` of `total` with rate and ETA, plus a free-form status text.
  void update(int64_t done, const std::string& status = "");
  void finish(const std::string& status = "");

 private:
  std::string label_;
  int64_t total_, first_;
  bool enabled_;
  bool is_tty_;
  std::chrono::steady_clock::time_point start_, last_print_;
};

}  // namespace erlvlm
