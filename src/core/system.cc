#include "erlvlm/core/system.h"

#include <malloc.h>
#if defined(__x86_64__) || defined(__i386__)
#include <xmmintrin.h>
#endif

#include <filesystem>
#include <fstream>
#include <sstream>
#include <unistd.h>

#include "erlvlm/core/error.h"

namespace erlvlm {

bool cpu_has_native_bf16() {
#if defined(__x86_64__) && defined(__GNUC__)
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx512bf16");
#else
  return false;
#endif
}

void flush_subnormals_to_zero() {
#if defined(__x86_64__) || defined(__i386__)
  constexpr unsigned kFlushToZero = 0x8000, kDenormalsAreZero = 0x0040;  // MXCSR bits
  _mm_setcsr(_mm_getcsr() | kFlushToZero | kDenormalsAreZero);
#endif
}

void keep_freed_memory_for_reuse() {
  // Never hand large blocks to mmap (each would be fresh, page-faulting memory) and never
  // trim the heap: a freed 300 MB activation buffer is reused by the next step as it is.
  mallopt(M_MMAP_MAX, 0);
  mallopt(M_TRIM_THRESHOLD, -1);  // -1 as size_t: never trim
  mallopt(M_TOP_PAD, 64 << 20);
  // One arena for every thread: a thread's own arena lives in mmap'd 64 MB heaps that glibc
  // unmaps when they empty, so threads allocating large tensors (the reward model's per-core
  // helpers, run_per_core) page-fault them afresh every time (measured with a thread per call:
  // 1.5 M faults, 12 s of system time in a 30 s benchmark).
  mallopt(M_ARENA_MAX, 1);
}

void write_file_atomic(const std::string& path, const std::string& text) {
  namespace fs = std::filesystem;
  fs::path target(path);
  if (target.has_parent_path()) fs::create_directories(target.parent_path());
  fs::path tmp = target;
  tmp += ".tmp." + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw Error("cannot write " + tmp.string());
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
    out.flush();
    if (!out) throw Error("cannot write " + tmp.string() + " (disk full?)");
  }
  std::error_code ec;
  fs::rename(tmp, target, ec);
  if (ec) throw Error("cannot move " + tmp.string() + " to " + path + ": " + ec.message());
}

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": file not found or unreadable");
  std::ostringstream os;
  os << in.rdbuf();
  return os.str();
}

}  // namespace erlvlm
