#pragma once
// The message of the erlvlm::Error that f throws, or "" when it throws none.
#include <functional>
#include <string>

#include "erlvlm/core/error.h"

namespace erlvlm::testing {

inline std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace erlvlm::testing
