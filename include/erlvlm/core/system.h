#pragma once
// Process-wide start-up settings.
#include <string>

namespace erlvlm {

// Keeps freed memory in the process for reuse instead of returning it to the kernel.
// On this kind of VM each fresh 4 KiB page costs ~13 us; libtorch frees and re-allocates
// hundreds of MB per training step, so glibc's default (mmap for large blocks, trim on free)
// made the reward-model step ~7x slower. Call once at the start of main().
void keep_freed_memory_for_reuse();

// Whether this CPU runs bfloat16 arithmetic natively (AVX512-BF16).
bool cpu_has_native_bf16();

// Writes `text` to `path` atomically (temporary file + rename), so a crash never leaves a
// half-written file in place of a good one.
void write_file_atomic(const std::string& path, const std::string& text);
std::string read_file(const std::string& path);

}  // namespace erlvlm
