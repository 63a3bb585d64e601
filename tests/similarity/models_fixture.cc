#include "models_fixture.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>

namespace erlvlm::similarity::testing {

namespace {
// Removes the folder when the test program ends.
struct Scratch {
  std::string path;
  ~Scratch() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
};
}  // namespace

std::string models_dir() {
  // One folder per process: ctest -j runs this program's tests side by side.
  static const Scratch scratch{std::string(ERLVLM_BINARY_DIR) + "/test_similarity_models/" + std::to_string(::getpid())};
  static const std::string dir = [] {
    const std::string& out = scratch.path;
    std::filesystem::remove_all(out);
    const std::string command = "/usr/bin/python3 '" + std::string(ERLVLM_SOURCE_DIR) +
                                "/tests/similarity/write_models.py' '" + out + "'";
    const int status = std::system(command.c_str());
    // Exit 3: torch or PIL missing (skip); anything else is a broken fixture (fail).
    if (WIFEXITED(status) && WEXITSTATUS(status) == 3) return std::string();
    EXPECT_EQ(status, 0) << command << " failed";
    return status == 0 ? out : std::string();
  }();
  return dir;
}

std::vector<uint8_t> pixel_frames(int64_t n, int64_t h, int64_t w, int64_t first) {
  std::vector<uint8_t> v(n * 3 * h * w);
  size_t k = 0;
  for (int64_t i = first; i < first + n; ++i)
    for (int64_t c = 0; c < 3; ++c)
      for (int64_t y = 0; y < h; ++y)
        for (int64_t x = 0; x < w; ++x) v[k++] = static_cast<uint8_t>((37 * i + 11 * c + 7 * y + 3 * x + (x * y) % 13) % 256);
  return v;
}

}  // namespace erlvlm::similarity::testing
