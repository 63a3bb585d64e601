#pragma once
// The flags every command that asks a teacher shares (rate, consistency, offline rate): each
// becomes a config override of teacher_config_schema().
#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "erlvlm/core/config.h"
#include "erlvlm/teacher/teacher.h"

namespace erlvlm::cli {

struct TeacherFlags {
  std::vector<std::string> config_files, overrides;
  std::string kind, description, base_url, model, cache_dir;
  int num_ratings = 0, concurrency = 0;
  bool no_cache = false;

  void add_to(CLI::App* cmd);
  // The teacher config: files, then the flags, then --set. A VLM's answers go to the user's
  // answer store unless --cache-dir or --no-cache says otherwise.
  Config resolve() const;
};

// What the queries cost (requests and tokens, reasoning included in the output) and how many
// failed, by kind; to stderr.
void print_teacher_summary(const teacher::TeacherStats& s);

}  // namespace erlvlm::cli
