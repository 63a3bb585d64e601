#pragma once
// A run directory: the one place that names a run's files, decides whether a folder may take a
// new run or be resumed, and holds the lock that keeps a second process out of a live run.
// erlvlm writes only into folders it made: a new run takes an absent or empty folder, never one
// that holds other things (a dataset, a user's files), and a resume takes one with config.yaml.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>

#include "erlvlm/core/config.h"

namespace erlvlm::train {

class RunDir {
 public:
  using path = std::filesystem::path;

  // Throw Error, touching nothing, unless `dir` can take a new run (absent or empty) or holds
  // a run to resume (config.yaml). Cheap: called before anything is built.
  static void check_new(const path& dir);
  static void check_resumable(const path& dir);

  // Take `dir` for a new run (creating it) or for resuming the run in it, locked (flock) for
  // this object's life; a second process gets an Error naming the folder. A new run's folder
  // that never received a file (building the run failed) is removed again by the destructor.
  static RunDir create(const path& dir);
  static RunDir resume(const path& dir);
  // The paths of a run, without the lock: for reading a run (erlvlm eval) while it may live.
  static RunDir unlocked(const path& dir);

  RunDir(RunDir&& other) noexcept;
  RunDir& operator=(RunDir&&) = delete;
  ~RunDir();

  const path& root() const { return root_; }
  path config() const { return root_ / "config.yaml"; }  // its presence marks a run
  path run_info() const { return root_ / "run.json"; }
  path metrics() const { return root_ / "metrics.csv"; }
  path sessions() const { return root_ / "sessions.csv"; }
  path ratings() const { return root_ / "ratings.jsonl"; }
  path preferences() const { return root_ / "preferences.jsonl"; }
  // Lines of ratings.jsonl / preferences.jsonl a resume dropped (written after the checkpoint).
  path after_checkpoint() const { return root_ / "after_checkpoint.jsonl"; }
  path images() const { return root_ / "images"; }
  path answers() const { return root_ / "answers"; }
  path expert_reward() const { return root_ / "expert_reward.csv"; }
  path checkpoints() const { return root_ / "checkpoints"; }
  // The newest complete checkpoint: checkpoints/latest, or .old while a save swapped them.
  path latest_checkpoint() const;
  bool has_checkpoint() const;
  // Writes a checkpoint with `write(folder)` into checkpoints/.tmp, then swaps it in as latest:
  // latest is always a complete checkpoint (or .old is, during the swap). When `write` throws (a
  // full disk), the partial checkpoint is removed and the last complete one stays.
  void save_checkpoint(const std::function<void(const path&)>& write) const;
  // A resume of a run stopped before its first checkpoint: drops a partial one.
  void remove_partial_checkpoint() const;

 private:
  RunDir(path root, int lock_fd, bool created) : root_(std::move(root)), lock_fd_(lock_fd), created_(created) {}
  static RunDir locked(const path& dir, bool created);

  path root_;
  int lock_fd_ = -1;
  bool created_ = false;  // this process made the folder
};

// The run's line files on resume: keep the first `keep_lines` lines of `path` (appending the
// rest to `overflow` when given); give a CSV written by an earlier version (whose columns are
// the first of `header`'s) the new header and empty cells for the added columns.
// A resume goes on with the run's own settings: throws Error naming the run and the first key whose
// value differs between the saved and the asked config, unless `may_change(key)`; `allowed`
// says in words which keys may change.
void check_resume_config(const Config& saved, const Config& asked, const std::function<bool(const std::string&)>& may_change,
                         const std::filesystem::path& run_dir, const std::string& allowed);

void truncate_lines(const std::filesystem::path& path, int64_t keep_lines, const std::filesystem::path& overflow);
void upgrade_csv_header(const std::filesystem::path& path, const std::string& header);
void append_text(const std::filesystem::path& path, const std::string& text);

}  // namespace erlvlm::train
