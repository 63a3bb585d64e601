#include "erlvlm/train/run_dir.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"

namespace erlvlm::train {
namespace fs = std::filesystem;

namespace {

bool holds_run(const fs::path& dir) { return fs::exists(dir / "config.yaml") || fs::exists(dir / "checkpoints"); }

// Whether `dir` holds nothing but empty folders (what a run's start may have made before failing).
bool holds_no_file(const fs::path& dir) {
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, ec); !ec && it != fs::recursive_directory_iterator(); it.increment(ec))
    if (!it->is_directory()) return false;
  return !ec;
}

}  // namespace

void RunDir::check_new(const path& dir) {
  std::error_code ec;
  if (!fs::exists(dir, ec)) return;
  if (!fs::is_directory(dir)) throw Error(dir.string() + " exists and is not a folder: choose another --run-dir");
  if (holds_run(dir))
    throw Error(dir.string() + " already holds a run; resume it with --resume " + dir.string() + " or choose another --run-dir");
  if (!fs::is_empty(dir, ec))
    throw Error(dir.string() + " is not empty and holds no run: a new run takes a new or empty folder (nothing in it was changed)");
}

void RunDir::check_resumable(const path& dir) {
  if (!fs::exists(dir / "config.yaml")) throw Error(dir.string() + " holds no run (no config.yaml) to resume");
}

RunDir RunDir::locked(const path& dir, bool created) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) throw Error("cannot open " + dir.string() + ": " + std::strerror(errno));
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    ::close(fd);
    if (err == EWOULDBLOCK)
      throw Error(dir.string() + " is in use by another erlvlm process (a run holds its folder while it runs)");
    throw Error("cannot lock " + dir.string() + ": " + std::strerror(err));
  }
  return RunDir(dir, fd, created);
}

RunDir RunDir::create(const path& dir) {
  check_new(dir);
  std::error_code ec;
  const bool created = fs::create_directories(dir, ec);
  if (ec) throw Error("cannot create " + dir.string() + ": " + ec.message());
  RunDir run = locked(dir, created);
  run.created_ = false;  // until checked below: never remove what another process started
  check_new(dir);        // again under the lock: another process may have started a run here
  run.created_ = created;
  return run;
}

RunDir RunDir::resume(const path& dir) {
  check_resumable(dir);
  return locked(dir, false);
}

RunDir RunDir::unlocked(const path& dir) { return RunDir(dir, -1, false); }

RunDir::RunDir(RunDir&& other) noexcept
    : root_(std::move(other.root_)), lock_fd_(other.lock_fd_), created_(other.created_) {
  other.lock_fd_ = -1;
  other.created_ = false;
}

RunDir::~RunDir() {
  if (created_ && holds_no_file(root_)) {
    std::error_code ec;
    fs::remove_all(root_, ec);
  }
  if (lock_fd_ >= 0) ::close(lock_fd_);  // releases the lock
}

fs::path RunDir::latest_checkpoint() const {
  const path latest = checkpoints() / "latest";
  if (!fs::exists(latest) && fs::exists(checkpoints() / ".old")) return checkpoints() / ".old";
  return latest;
}

bool RunDir::has_checkpoint() const { return fs::exists(latest_checkpoint() / "state.json"); }

void RunDir::save_checkpoint(const std::function<void(const path&)>& write) const {
  const path tmp = checkpoints() / ".tmp", latest = checkpoints() / "latest", old = checkpoints() / ".old";
  try {
    fs::remove_all(tmp);
    fs::create_directories(tmp);
    write(tmp);
  } catch (...) {
    std::error_code ec;
    fs::remove_all(tmp, ec);
    throw;
  }
  fs::remove_all(old);
  if (fs::exists(latest)) fs::rename(latest, old);
  fs::rename(tmp, latest);
  fs::remove_all(old);
}

void RunDir::remove_partial_checkpoint() const {
  std::error_code ec;
  fs::remove_all(checkpoints() / ".tmp", ec);
}

void truncate_lines(const fs::path& path, int64_t keep_lines, const fs::path& overflow) {
  if (!fs::exists(path)) return;
  std::ifstream in(path);
  std::string line, kept, extra;
  int64_t n = 0;
  while (std::getline(in, line)) {
    if (n < keep_lines)
      kept += line + "\n";
    else
      extra += line + "\n";
    ++n;
  }
  if (!extra.empty() && !overflow.empty()) append_text(overflow, extra);
  write_file_atomic(path.string(), kept);
}

// Columns are only ever added at the end, so an older header is a prefix of the new one; any
// other header is an error, as appending would mix up the columns.
void upgrade_csv_header(const fs::path& path, const std::string& header) {
  std::ifstream in(path);
  std::string first;
  if (!std::getline(in, first) || first + "\n" == header) return;
  const std::string wanted = header.substr(0, header.size() - 1);  // without its newline
  if (wanted.compare(0, first.size() + 1, first + ",") != 0)
    throw Error("cannot resume: " + path.string() + " has other columns than this version writes (" + first + ")");
  const std::string pad(std::count(wanted.begin() + static_cast<std::ptrdiff_t>(first.size()), wanted.end(), ','), ',');
  std::string text = header, line;
  while (std::getline(in, line)) text += line + pad + "\n";
  write_file_atomic(path.string(), text);
}

void append_text(const fs::path& path, const std::string& text) {
  std::ofstream o(path, std::ios::app | std::ios::binary);
  o << text;
  o.flush();
  if (!o) throw Error("cannot write " + path.string() + " (disk full?)");
}

void check_resume_config(const Config& saved, const Config& asked, const std::function<bool(const std::string&)>& may_change,
                         const std::filesystem::path& run_dir, const std::string& allowed) {
  for (const auto& k : asked.schema().keys()) {
    if (may_change(k.key) || !saved.schema().find(k.key)) continue;
    const std::string a = saved.value_text(k.key), b = asked.value_text(k.key);
    if (a != b)
      throw Error("cannot resume " + run_dir.string() + ": it was made with " + k.key + "=" + a + ", this asks " + k.key +
                  "=" + b + " (" + allowed + ")");
  }
}

}  // namespace erlvlm::train
