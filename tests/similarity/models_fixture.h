#pragma once
// The tiny TorchScript model folders write_models.py makes (once per test program), and the
// frames of its formula.
#include <cstdint>
#include <string>
#include <vector>

namespace erlvlm::similarity::testing {

inline constexpr const char* kSkipMessage =
    "write_models.py needs Debian's python3-torch and python3-pil for /usr/bin/python3 (apt-get install "
    "python3-torch python3-pil); the similarity models' tests that need TorchScript files are skipped";

// The folder of models, or "" when /usr/bin/python3 lacks torch (the caller skips).
std::string models_dir();

// write_models.py's frames: n x 3 x h x w uint8, pixel (i, c, y, x) of frame i = first + index.
std::vector<uint8_t> pixel_frames(int64_t n, int64_t h, int64_t w, int64_t first);

}  // namespace erlvlm::similarity::testing
