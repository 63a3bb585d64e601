#pragma once
// Helpers shared by the reward tests: scratch folders and expecting a one-line error.
#include <gtest/gtest.h>

#include <filesystem>
#include <functional>
#include <string>

#include "../common/scratch_dir.h"
#include "erlvlm/core/error.h"

namespace erlvlm::testing {


// Runs f, expects an erlvlm::Error whose message contains every `parts`; returns the message.
inline std::string expect_error(const std::function<void()>& f, std::initializer_list<std::string> parts) {
  std::string msg;
  try {
    f();
  } catch (const Error& e) {
    msg = e.what();
  }
  EXPECT_FALSE(msg.empty()) << "expected an erlvlm::Error";
  EXPECT_EQ(msg.find('\n'), std::string::npos) << "error should be one line: " << msg;
  for (const auto& p : parts) EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' not in: " << msg;
  return msg;
}

}  // namespace erlvlm::testing
