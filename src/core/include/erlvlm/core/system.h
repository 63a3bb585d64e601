#pragma once
// Process-wide start-up settings, and reading and writing whole files.
#include <cstddef>
#include <nlohmann/json_fwd.hpp>
#include <string>

namespace erlvlm {

// Keeps freed memory in the process for reuse instead of returning it to the kernel.
// Fresh pages are expensive on the VMs we run on, and libtorch frees and re-allocates hundreds
// of MB per training step: with glibc's default (mmap for large blocks, trim on free) the
// reward-model step was several times slower (docs/PERFORMANCE.md). Call once at the start of main().
void keep_freed_memory_for_reuse();

// Treats float and double values below the normal range (subnormals, < 1.2e-38 in float) as
// zero on the calling thread, in results and in inputs (SSE/AVX's FTZ and DAZ modes); threads
// it creates afterwards inherit the mode. Why: x86 CPUs handle a subnormal operand with a slow
// microcode assist, and SAC's Adam keeps them: a unit whose gradient is 0 sees its first moment
// shrink by 0.9 a step into the subnormal range, where rounding holds it for good (0.9 x 4
// times the smallest subnormal rounds back to 4 times it); in the sweep-into preset many of a
// bias's moments became subnormal and the loop's steps slowed (docs/LOG.md). Nothing computed
// here needs them. Call at the
// start of main(); reward::set_compute_threads also sets it on every OpenMP thread.
void flush_subnormals_to_zero();

// The widest instruction set erlvlm's own kernels use on this CPU, decided once for the process:
// AVX512-BF16 (bf16 inference and fits), AVX-512 (F and BW), AVX2 with FMA, or neither
// (libtorch's kernels only). The environment variable ERLVLM_CPU_LEVEL (baseline, avx2, avx512,
// avx512-bf16) lowers it, never raises it: the whole suite can run each path on one machine.
enum class CpuLevel { Baseline, Avx2, Avx512, Avx512Bf16 };
CpuLevel cpu_level();  // throws Error for an ERLVLM_CPU_LEVEL it does not know
const char* cpu_level_name(CpuLevel level);

// Whether bfloat16 arithmetic runs natively here (cpu_level() is AVX512-BF16).
bool cpu_has_native_bf16();

// Why `relative` cannot name a file inside the folder it is relative to, or "" when it can: a
// NUL byte (the C calls would stop there), empty, absolute, or climbing out with "..". Lexical:
// a symlink inside the folder may still point elsewhere.
std::string relative_path_problem(const std::string& relative, const std::string& folder = "its folder");

// Writes `text` to `path` atomically (temporary file + rename), so a crash never leaves a
// half-written file in place of a good one.
void write_file_atomic(const std::string& path, const std::string& text);

// Caps on files read whole, so that a wrong or hostile file fails fast instead of filling memory.
constexpr size_t kMaxConfigFileBytes = size_t{4} << 20;    // YAML configs, dataset.yaml
constexpr size_t kMaxImageFileBytes = size_t{64} << 20;    // one PNG or JPEG
constexpr size_t kMaxRatingsFileBytes = size_t{1} << 30;  // a dataset's ratings.jsonl

// The contents of `path`, which must be a regular file (after following symlinks) of at most
// `max_bytes` bytes. A directory, FIFO, socket or device (/dev/zero) is refused without being
// read, and a FIFO is never waited on. Every failure is a one-line erlvlm::Error that starts with
// `path` and says what it is (`what`: "config file", "image file", ...).
std::string read_regular_file(const std::string& path, size_t max_bytes,
                              const std::string& what = "file");
// read_regular_file without a size cap (checkpoints, answer stores).
std::string read_file(const std::string& path);
// A JSON document read with read_regular_file; a parse error is an erlvlm::Error naming `path`.
nlohmann::json read_json_file(const std::string& path, size_t max_bytes = kMaxConfigFileBytes);

}  // namespace erlvlm
