#pragma once
// Which vector width the hand-written float loops (conv_infer_kernel.cc, conv_grad_kernel.cc)
// run at: AVX-512 where the CPU has AVX-512F and BW, else AVX2 with FMA (AMD's Zen 2 and 3,
// Intel's client cores), else none (the callers use torch's own kernels).
namespace erlvlm::reward::kernels {

bool float_loops_available();
// Whether they run at AVX-512's width: the CPU has it and use_avx2_float_loops did not say no.
bool float_loops_avx512();
// The AVX2 loops even on an AVX-512 CPU: lets the tests and benchmarks run them on any CPU with
// AVX2. Not for use while loops run.
void use_avx2_float_loops(bool only_avx2);

}  // namespace erlvlm::reward::kernels
