#pragma once
// User-facing errors. An erlvlm::Error carries one line that names the thing that is wrong
// (a file and line, a config key, an endpoint) and, where possible, what to do about it.
// The CLI prints it as "erlvlm: error: <message>" and exits non-zero; library code throws it
// instead of crashing so a long run can record the failure and go on.
#include <stdexcept>
#include <string>

namespace erlvlm {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace erlvlm
