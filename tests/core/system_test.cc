#include "erlvlm/core/system.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <thread>

#include "erlvlm/core/error.h"
#include "hostile_input.h"

namespace {

// The smallest normal float, halved: a subnormal unless the thread flushes it to zero.
float half_of_smallest_normal(float scale) { return std::numeric_limits<float>::min() * scale; }

}  // namespace

TEST(FlushSubnormals, ResultsBelowTheNormalRangeBecomeZeroHereAndInLaterThreads) {
  erlvlm::flush_subnormals_to_zero();
  volatile float half = 0.5f;  // volatile: computed at run time, under the thread's mode
  EXPECT_EQ(half_of_smallest_normal(half), 0.0f);
  float in_thread = -1.0f;
  std::thread([&] { in_thread = half_of_smallest_normal(half); }).join();
  EXPECT_EQ(in_thread, 0.0f);
  // Normal values are untouched.
  volatile float two = 2.0f;
  EXPECT_EQ(half_of_smallest_normal(two), 2.0f * std::numeric_limits<float>::min());
}

namespace erlvlm {
namespace {
using hostile::expect_error_quickly;
using hostile::fresh_dir;

std::string write(const std::string& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

TEST(ReadRegularFile, ReadsARegularFileWhole) {
  auto dir = fresh_dir("read_ok");
  std::string text("a\0b\nc", 5);
  write(dir + "/f.bin", text);
  EXPECT_EQ(read_regular_file(dir + "/f.bin", 5), text);
  std::filesystem::create_symlink(dir + "/f.bin", dir + "/link");  // symlinks are followed
  EXPECT_EQ(read_file(dir + "/link"), text);
}

TEST(ReadRegularFile, RefusesFilesOverTheCap) {
  auto dir = fresh_dir("read_cap");
  write(dir + "/big.yaml", std::string(101, 'x'));
  expect_error_quickly([&] { read_regular_file(dir + "/big.yaml", 100, "config file"); },
                       {dir + "/big.yaml: config file is 101 bytes, over the limit of 100 bytes"});
}

TEST(ReadRegularFile, RefusesDirectoriesFifosAndDevicesWithoutBlocking) {
  auto dir = fresh_dir("read_kinds");
  expect_error_quickly([&] { read_file(dir); }, {dir + ": file is a directory, not a regular file"});
  auto fifo = hostile::make_fifo(dir + "/fifo");
  expect_error_quickly([&] { read_file(fifo); }, {fifo, "is a FIFO"});
  std::filesystem::create_symlink("/dev/zero", dir + "/zero.png");
  expect_error_quickly([&] { read_regular_file(dir + "/zero.png", 1 << 20, "image file"); },
                       {dir + "/zero.png: image file is a character device"});
  std::filesystem::create_symlink("/dev/urandom", dir + "/random.yaml");
  expect_error_quickly([&] { read_file(dir + "/random.yaml"); }, {"random.yaml", "character device"});
}

TEST(ReadRegularFile, MissingFilesAndNulBytesAreNamed) {
  expect_error_quickly([] { read_file("/nonexistent/x.json"); }, {"/nonexistent/x.json: file not found"});
  auto dir = fresh_dir("read_nul");
  write(dir + "/a", "text");
  expect_error_quickly([&] { read_file(dir + "/a" + std::string(1, '\0') + "b"); }, {"NUL"});
}

TEST(ReadJsonFile, TruncatedOrCorruptJsonNamesTheFile) {
  auto dir = fresh_dir("read_json");
  write(dir + "/run.json", "{\"replay_capacity\": 100}");
  EXPECT_EQ(read_json_file(dir + "/run.json").at("replay_capacity").get<int>(), 100);
  write(dir + "/run.json", "{\"replay_capacity\": 10");
  expect_error_quickly([&] { read_json_file(dir + "/run.json"); }, {dir + "/run.json: malformed JSON"});
  write(dir + "/run.json", "");
  expect_error_quickly([&] { read_json_file(dir + "/run.json"); }, {"run.json: malformed JSON"});
}

}  // namespace
}  // namespace erlvlm

// A write that fails midway (a file size limit stands in for a full disk) keeps the old file
// and leaves no temporary beside it.
TEST(WriteFileAtomic, AFailedWriteKeepsTheOldFileAndNoTemporary) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "erlvlm_write_atomic";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string path = (dir / "metrics.csv").string();
  erlvlm::write_file_atomic(path, "old\n");
  pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    signal(SIGXFSZ, SIG_IGN);
    rlimit limit{4096, 4096};
    setrlimit(RLIMIT_FSIZE, &limit);
    try {
      erlvlm::write_file_atomic(path, std::string(1 << 20, 'x'));
    } catch (const erlvlm::Error& e) {
      _exit(std::string(e.what()).find("cannot write " + path) == 0 ? 3 : 4);
    }
    _exit(0);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  EXPECT_EQ(WEXITSTATUS(status), 3);
  EXPECT_EQ(erlvlm::read_file(path), "old\n");
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    ++files;
    EXPECT_EQ(e.path().filename(), "metrics.csv");
  }
  EXPECT_EQ(files, 1);
}
