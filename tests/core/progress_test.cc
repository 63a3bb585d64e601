#include "erlvlm/core/progress.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <thread>

namespace erlvlm {
namespace {

// Runs f with stderr sent to a file; returns what it wrote.
template <typename F>
std::string stderr_of(F&& f) {
  std::fflush(stderr);
  const std::string path = ::testing::TempDir() + "progress_stderr.txt";
  FILE* file = std::fopen(path.c_str(), "w");
  const int saved = dup(STDERR_FILENO);
  dup2(fileno(file), STDERR_FILENO);
  f();
  std::fflush(stderr);
  dup2(saved, STDERR_FILENO);
  close(saved);
  std::fclose(file);
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// A resumed run's progress line: the rate counts the steps of this process only (100 steps
// here, not the 900 done before), so its ETA is not 10x too short.
TEST(Progress, RateCountsOnlyThisProcessesWork) {
  double rate = 0, elapsed = 0;
  auto text = stderr_of([&] {
    const auto t0 = std::chrono::steady_clock::now();
    Progress p("train", 1000, true, 900);
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    p.update(1000);  // the end: always printed
    elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  });
  auto at = text.find("1000/1000 (");
  ASSERT_NE(at, std::string::npos) << text;
  rate = std::stod(text.substr(at + 11));
  EXPECT_LE(rate, 100 / 0.05 * 1.01) << text;  // at least 50 ms for 100 steps
  EXPECT_GE(rate, 100 / elapsed * 0.99) << text;
}

}  // namespace
}  // namespace erlvlm
