#pragma once
// The one instruction-set choice of the hand-written kernels (conv_infer_*.cc, conv_grad_*.cc):
// cpu_level() (core/system.h), decided once at start-up, ERLVLM_CPU_LEVEL lowering it. At
// Avx512Bf16 the bf16 inference runs; from Avx512 the float loops run at AVX-512's width
// (F and BW); at Avx2 (with FMA) in their AVX2 versions; at Baseline torch's kernels run instead.
// Every level's loops live in a file of their own and are compiled per function for it (target
// attributes), so the rest of the program runs on any x86-64 CPU.
#include "erlvlm/core/system.h"

#define ERLVLM_AVX2_TARGET __attribute__((target("avx2,fma")))
// The bf16 loops and the float ones at AVX-512's width share this target: the float ones use no
// bf16 instruction (GCC emits those only from their intrinsics) and run on CPUs without it.
#define ERLVLM_AVX512_TARGET __attribute__((target("avx512f,avx512bw,avx512bf16")))

namespace erlvlm::reward::kernels {

// The level the kernels run at: cpu_level(), or lower inside a LevelCap.
CpuLevel level();

// The lowest level that runs a precision's kernels (inference, and in float a fit's forward and
// weight gradients): AVX512-BF16 for bf16, AVX2 with FMA for float.
constexpr CpuLevel level_for(bool bf16) { return bf16 ? CpuLevel::Avx512Bf16 : CpuLevel::Avx2; }

// Lowers level() for a scope (tests: the AVX2 loops on an AVX-512 CPU in the same process),
// undone however the scope ends. Not for use while kernels run on other threads.
class LevelCap {
 public:
  explicit LevelCap(CpuLevel cap);
  ~LevelCap();
  LevelCap(const LevelCap&) = delete;
  LevelCap& operator=(const LevelCap&) = delete;

 private:
  CpuLevel before_;
};

}  // namespace erlvlm::reward::kernels
