#pragma once
// Which vector width the hand-written float loops (conv_infer_kernel.cc, conv_grad_kernel.cc)
// run at: AVX-512 where the CPU has AVX-512F and BW, else AVX2 with FMA (AMD's Zen 2 and 3,
// Intel's client cores), else none (the callers use torch's own kernels).

// The AVX2 loops' target: each is compiled for it alone, and reached only where the CPU has it.
#define ERLVLM_AVX2_TARGET __attribute__((target("avx2,fma")))

namespace erlvlm::reward::kernels {

// AVX-512F and BW (every AVX-512 server CPU since 2017 has both), whatever the override says.
bool cpu_has_avx512();
bool float_loops_available();
// Whether they run at AVX-512's width: the CPU has it and use_avx2_float_loops did not say no.
bool float_loops_avx512();
// The AVX2 loops even on an AVX-512 CPU (one that also has AVX2 and FMA): lets the tests run
// them on any CPU with AVX2. Not for use while loops run.
void use_avx2_float_loops(bool only_avx2);

// use_avx2_float_loops(true) for a scope, undone however the scope ends (a failed test's
// exception included).
struct Avx2FloatLoopsScope {
  Avx2FloatLoopsScope() { use_avx2_float_loops(true); }
  ~Avx2FloatLoopsScope() { use_avx2_float_loops(false); }
  Avx2FloatLoopsScope(const Avx2FloatLoopsScope&) = delete;
  Avx2FloatLoopsScope& operator=(const Avx2FloatLoopsScope&) = delete;
};

}  // namespace erlvlm::reward::kernels
