#pragma once
// Process-wide start-up settings.
#include <string>

namespace erlvlm {

// Keeps freed memory in the process for reuse instead of returning it to the kernel.
// On this kind of VM each fresh 4 KiB page costs ~13 us; libtorch frees and re-allocates
// hundreds of MB per training step, so glibc's default (mmap for large blocks, trim on free)
// made the reward-model step ~7x slower. Call once at the start of main().
void keep_freed_memory_for_reuse();

// Treats float and double values below the normal range (subnormals, < 1.2e-38 in float) as
// zero on the calling thread, in results and in inputs (SSE/AVX's FTZ and DAZ modes); threads
// it creates afterwards inherit the mode. Why: x86 CPUs handle a subnormal operand with a slow
// microcode assist, and SAC's Adam keeps them: a unit whose gradient is 0 sees its first moment
// shrink by 0.9 a step into the subnormal range, where rounding holds it for good (0.9 x 4
// times the smallest subnormal rounds back to 4 times it). After 2,500 steps of the sweep-into
// preset 13-23% of a bias's moments were subnormal, and the loop's steps took 44-50 ms against
// 41 with the flush (Intel VM; docs/TRAIN.md). Nothing computed here needs them. Call at the
// start of main(); reward::set_compute_threads also sets it on every OpenMP thread.
void flush_subnormals_to_zero();

// Whether this CPU runs bfloat16 arithmetic natively (AVX512-BF16).
bool cpu_has_native_bf16();

// Writes `text` to `path` atomically (temporary file + rename), so a crash never leaves a
// half-written file in place of a good one.
void write_file_atomic(const std::string& path, const std::string& text);
std::string read_file(const std::string& path);

}  // namespace erlvlm
