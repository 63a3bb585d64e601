#pragma once
// Shared by the teacher tests: configs pointed at a FakeVlm, small images, a temp folder.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "erlvlm/core/config.h"
#include "erlvlm/teacher/teacher.h"

namespace erlvlm::teacher::testing {

inline const char* kSecret = "sk-test-SECRET-0123456789";

// A config for `kind` against `url`, with fast retries, plus `extra` key=value overrides.
inline Config fast_config(const std::string& kind, const std::string& url,
                          std::vector<std::string> extra = {}) {
  setenv("ERLVLM_TEST_KEY", kSecret, 1);
  std::vector<std::string> o = {"teacher.kind=" + kind,
                                "teacher.base_url=" + url,
                                "teacher.api_key_env=ERLVLM_TEST_KEY",
                                "teacher.backoff_base_s=0.01",
                                "teacher.backoff_max_s=0.05",
                                "teacher.timeout_s=0.5",
                                "teacher.connect_timeout_s=0.5",
                                "teacher.concurrency=1",
                                "task_description=The drawer is opened."};
  if (kind == "openai") o.push_back("teacher.model=test-vlm");
  for (auto& e : extra) o.push_back(std::move(e));
  return Config::resolve(teacher_config_schema(), {}, o);
}

inline Image test_image(int seed = 0, int w = 16, int h = 12) {
  Image img(w, h);
  for (size_t i = 0; i < img.pixels.size(); ++i) img.pixels[i] = static_cast<uint8_t>(i * 7 + seed * 31);
  return img;
}

inline Segment one_frame(int seed = 0) {
  Segment s;
  s.frames = {test_image(seed)};
  return s;
}

inline std::string temp_dir(const std::string& name) {
  auto p = std::filesystem::temp_directory_path() /
           ("erlvlm_teacher_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  return p.string();
}

}  // namespace erlvlm::teacher::testing
