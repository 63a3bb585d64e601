#include "teacher_flags.h"

#include <cstdio>
#include <nlohmann/json.hpp>

#include "erlvlm/teacher/store.h"

namespace erlvlm::cli {

using teacher::teacher_config_schema;

void TeacherFlags::add_to(CLI::App* cmd) {
  cmd->add_option("--teacher", kind, "synthetic | gemini | openai (config teacher.kind)");
  cmd->add_option("--num-ratings", num_ratings, "rating levels n (config num_ratings)");
  cmd->add_option("--base-url", base_url, "endpoint base URL (config teacher.base_url)");
  cmd->add_option("--model", model, "model of both stages (config teacher.model)");
  auto* dir = cmd->add_option("--cache-dir", cache_dir,
                              "answer store folder (config teacher.cache_dir; default $XDG_CACHE_HOME/erlvlm/answers)");
  cmd->add_flag("--no-cache", no_cache, "keep no answer store (every query is asked and paid for)")->excludes(dir);
  cmd->add_option("--concurrency", concurrency, "concurrent requests (config teacher.concurrency)");
  cmd->add_option("--config", config_files, "YAML config file (repeatable), applied in order")->allow_extra_args(false);
  cmd->add_option("--set", overrides, "key=value config override (repeatable), after the files")->allow_extra_args(false);
}

Config TeacherFlags::resolve() const {
  // String values are written as JSON strings so that YAML reads them back verbatim.
  auto str = [](const std::string& k, const std::string& v) { return k + "=" + nlohmann::json(v).dump(); };
  std::vector<std::string> o;
  if (!kind.empty()) o.push_back(str("teacher.kind", kind));
  if (!description.empty()) o.push_back(str("task_description", description));
  if (!base_url.empty()) o.push_back(str("teacher.base_url", base_url));
  if (!model.empty()) o.push_back(str("teacher.model", model));
  if (!cache_dir.empty()) o.push_back(str("teacher.cache_dir", cache_dir));
  if (num_ratings > 0) o.push_back("num_ratings=" + std::to_string(num_ratings));
  if (concurrency > 0) o.push_back("teacher.concurrency=" + std::to_string(concurrency));
  o.insert(o.end(), overrides.begin(), overrides.end());
  Config config = Config::resolve(teacher_config_schema(), config_files, o);
  // A paid answer is kept unless the user says otherwise: the user's store, shared by every
  // command that asks a VLM (a run directory keeps its own).
  if (no_cache) config.set("teacher.cache_dir", "\"\"", "--no-cache");
  else if (!config.is_set("teacher.cache_dir") && config.get_string("teacher.kind") != "synthetic")
    config.set("teacher.cache_dir", nlohmann::json(teacher::default_store_dir()).dump(), "default answer store");
  return config;
}

void print_teacher_summary(const teacher::TeacherStats& s) {
  if (s.requests > 0)
    std::fprintf(stderr, "erlvlm: %lld requests, %lld input tokens, %lld output tokens (%lld reasoning)\n",
                 static_cast<long long>(s.requests), static_cast<long long>(s.input_tokens),
                 static_cast<long long>(s.output_tokens), static_cast<long long>(s.reasoning_tokens));
  std::string parts;
  for (const auto& [k, v] : s.failures) parts += (parts.empty() ? "" : ", ") + k + " " + std::to_string(v);
  if (!parts.empty()) std::fprintf(stderr, "erlvlm: failed queries: %s\n", parts.c_str());
}

}  // namespace erlvlm::cli
