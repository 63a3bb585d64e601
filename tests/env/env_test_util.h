#pragma once
// Shared helpers for the env tests: making envs for a (task, asset source) pair, and the
// parameter list that covers both sources when MetaWorld's assets are present.
#include <gtest/gtest.h>

#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

#include "erlvlm/env/env.h"

namespace erlvlm::env::testing {

inline std::string metaworld_assets_dir() { return std::string(ERLVLM_SHARED_DIR) + "/metaworld/assets"; }
inline bool have_metaworld_assets() {
  return std::filesystem::is_regular_file(metaworld_assets_dir() + "/sawyer_xyz/sawyer_drawer.xml");
}

struct EnvCase {
  std::string task;
  std::string assets;  // "builtin" or "metaworld"
};

inline void PrintTo(const EnvCase& c, std::ostream* os) { *os << c.task << " (" << c.assets << ")"; }

inline std::string case_name(const ::testing::TestParamInfo<EnvCase>& info) {
  std::string name = info.param.task + "_" + info.param.assets;
  for (char& c : name)
    if (c == '-') c = '_';
  return name;
}

inline std::vector<EnvCase> all_cases() {
  std::vector<EnvCase> cases;
  for (const std::string& task : task_names())
    for (const char* assets : {"builtin", "metaworld"}) cases.push_back({task, assets});
  return cases;
}

// Skips the test (GTEST_SKIP must run in the test body) when the source is absent.
#define ERLVLM_SKIP_WITHOUT_ASSETS(env_case)                                        \
  if ((env_case).assets == "metaworld" && !::erlvlm::env::testing::have_metaworld_assets()) \
  GTEST_SKIP() << "MetaWorld assets not found at " << ::erlvlm::env::testing::metaworld_assets_dir()

inline std::unique_ptr<Env> make_test_env(const EnvCase& c, std::vector<std::string> overrides = {}) {
  overrides.push_back("task=" + c.task);
  overrides.push_back(c.assets == "builtin" ? "assets=builtin" : "assets=metaworld:" + metaworld_assets_dir());
  return make_env(Config::resolve(env_config_schema(), {}, overrides));
}

}  // namespace erlvlm::env::testing
