#pragma once
// Helpers for tests of hostile input (FIFOs, devices, bombs), shared by the core and reward tests.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <future>
#include <initializer_list>
#include <memory>
#include <string>
#include <thread>
#include <typeinfo>

#include "../common/scratch_dir.h"
#include "erlvlm/core/error.h"

namespace erlvlm::hostile {

// An empty folder of its own under the temporary directory.
inline std::string fresh_dir(const std::string& name) { return testing::scratch_dir("hostile_" + name); }

inline std::string make_fifo(const std::string& path) {
  std::filesystem::remove(path);
  EXPECT_EQ(::mkfifo(path.c_str(), 0600), 0) << path;
  return path;
}

// Runs f and returns the erlvlm::Error message it throws ("" when it returns; any other
// exception is a test failure). f runs on its own thread: a read that blocks (on a FIFO)
// would hang the suite, so past the deadline the program exits with a message instead.
inline std::string error_within_deadline(std::function<void()> f) {
  auto result = std::make_shared<std::promise<std::string>>();
  std::future<std::string> message = result->get_future();
  std::thread([f, result] {
    try {
      f();
      result->set_value("");
    } catch (const Error& e) {
      result->set_value(e.what());
    } catch (const std::exception& e) {
      ADD_FAILURE() << "threw a " << typeid(e).name() << ", not an erlvlm::Error: " << e.what();
      result->set_value("");
    } catch (...) {
      ADD_FAILURE() << "threw something that is not a std::exception";
      result->set_value("");
    }
  }).detach();
  if (message.wait_for(std::chrono::seconds(10)) != std::future_status::ready) {
    std::fprintf(stderr, "FAILED: still running after 10 s (blocked on a FIFO? an endless loop?)\n");
    std::_Exit(1);
  }
  return message.get();
}

// error_within_deadline, expecting a one-line message that holds each of `parts`.
inline std::string expect_error_quickly(std::function<void()> f,
                                        std::initializer_list<std::string> parts) {
  std::string msg = error_within_deadline(std::move(f));
  EXPECT_FALSE(msg.empty()) << "expected an erlvlm::Error";
  EXPECT_EQ(msg.find('\n'), std::string::npos) << "error should be one line: " << msg;
  for (const auto& p : parts) EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' not in: " << msg;
  return msg;
}

}  // namespace erlvlm::hostile
