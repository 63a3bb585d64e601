#include "float_isa.h"

#include <atomic>

#include "erlvlm/core/system.h"

namespace erlvlm::reward::kernels {

namespace {
std::atomic<bool> avx2_only{false};

bool cpu_supports(bool avx512) { return cpu_level() >= (avx512 ? CpuLevel::Avx512 : CpuLevel::Avx2); }
}  // namespace

bool cpu_has_avx512() {
  static const bool avx512 = cpu_supports(true);
  return avx512;
}

bool float_loops_available() {
  static const bool available = cpu_has_avx512() || cpu_supports(false);
  return available;
}

bool float_loops_avx512() {
  static const bool avx2 = cpu_supports(false);
  return cpu_has_avx512() && !(avx2 && avx2_only.load(std::memory_order_relaxed));
}

void use_avx2_float_loops(bool only_avx2) { avx2_only.store(only_avx2, std::memory_order_relaxed); }

}  // namespace erlvlm::reward::kernels
