#include "kernel_level.h"

#include <algorithm>
#include <atomic>

namespace erlvlm::reward::kernels {

namespace {
std::atomic<CpuLevel> cap{CpuLevel::Avx512Bf16};
}  // namespace

CpuLevel level() { return std::min(cpu_level(), cap.load(std::memory_order_relaxed)); }

LevelCap::LevelCap(CpuLevel to) : before_(cap.load()) { cap.store(std::min(before_, to)); }
LevelCap::~LevelCap() { cap.store(before_); }

}  // namespace erlvlm::reward::kernels
