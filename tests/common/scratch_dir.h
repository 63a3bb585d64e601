#pragma once
// An empty folder of the test's own under the temporary directory, named after `name`.
#include <filesystem>
#include <string>

namespace erlvlm::testing {

inline std::string scratch_dir(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() / ("erlvlm_test_" + name);
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir.string();
}

}  // namespace erlvlm::testing
