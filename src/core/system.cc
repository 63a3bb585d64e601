#include "erlvlm/core/system.h"

#include <malloc.h>
#if defined(__x86_64__) || defined(__i386__)
#include <xmmintrin.h>
#endif

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>

#include "erlvlm/core/error.h"

namespace erlvlm {

namespace {

CpuLevel detected_cpu_level() {
#if defined(__x86_64__) && defined(__GNUC__)
  __builtin_cpu_init();
  const bool avx512 = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw");
  if (avx512 && __builtin_cpu_supports("avx512bf16")) return CpuLevel::Avx512Bf16;
  if (avx512) return CpuLevel::Avx512;
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return CpuLevel::Avx2;
#endif
  return CpuLevel::Baseline;
}

CpuLevel chosen_cpu_level() {
  const CpuLevel detected = detected_cpu_level();
  const char* cap = std::getenv("ERLVLM_CPU_LEVEL");
  if (!cap || !*cap) return detected;
  for (CpuLevel level : {CpuLevel::Baseline, CpuLevel::Avx2, CpuLevel::Avx512, CpuLevel::Avx512Bf16})
    if (std::string(cap) == cpu_level_name(level)) return std::min(level, detected);
  throw Error(std::string("ERLVLM_CPU_LEVEL=") + cap + ": expected baseline, avx2, avx512 or avx512-bf16");
}

}  // namespace

CpuLevel cpu_level() {
  static const CpuLevel level = chosen_cpu_level();
  return level;
}

const char* cpu_level_name(CpuLevel level) {
  switch (level) {
    case CpuLevel::Baseline: return "baseline";
    case CpuLevel::Avx2: return "avx2";
    case CpuLevel::Avx512: return "avx512";
    case CpuLevel::Avx512Bf16: return "avx512-bf16";
  }
  return "?";
}

bool cpu_has_native_bf16() { return cpu_level() == CpuLevel::Avx512Bf16; }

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
  // helpers, run_per_core) page-fault them afresh every time (docs/LOG.md).
  mallopt(M_ARENA_MAX, 1);
}

std::string relative_path_problem(const std::string& relative, const std::string& folder) {
  if (relative.find('\0') != std::string::npos) return "contains a NUL byte";
  if (relative.empty()) return "is empty";
  const std::filesystem::path p(relative);
  if (p.is_absolute()) return "is absolute";
  const std::filesystem::path normal = p.lexically_normal();
  if (!normal.empty() && *normal.begin() == "..") return "leaves " + folder;
  return "";
}

void write_file_atomic(const std::string& path, const std::string& text) {
  namespace fs = std::filesystem;
  fs::path target(path);
  if (target.has_parent_path()) fs::create_directories(target.parent_path());
  fs::path tmp = target;
  tmp += ".tmp." + std::to_string(::getpid());
  std::error_code ec;
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw Error("cannot write " + tmp.string());
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
    out.close();
    if (!out) {  // the partial temporary goes: a full disk must not keep it for good
      fs::remove(tmp, ec);
      throw Error("cannot write " + path + " (disk full?)");
    }
  }
  fs::rename(tmp, target, ec);
  if (ec) {
    std::error_code ignored;
    fs::remove(tmp, ignored);
    throw Error("cannot move " + tmp.string() + " to " + path + ": " + ec.message());
  }
}

namespace {

// What a non-regular file is, for the error message.
const char* kind_of(mode_t mode) {
  if (S_ISDIR(mode)) return "a directory";
  if (S_ISFIFO(mode)) return "a FIFO";
  if (S_ISSOCK(mode)) return "a socket";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  return "not a regular file";
}

std::string byte_text(size_t bytes) {
  if (bytes >= (size_t{1} << 20) && bytes % (size_t{1} << 20) == 0)
    return std::to_string(bytes >> 20) + " MiB";
  return std::to_string(bytes) + " bytes";
}

struct FdCloser {
  int fd;
  ~FdCloser() { ::close(fd); }
};

}  // namespace

std::string read_regular_file(const std::string& path, size_t max_bytes, const std::string& what) {
  // The C calls stop at a NUL, so such a path would name a different file.
  if (path.find('\0') != std::string::npos) throw Error(what + " path contains a NUL byte");
  auto fail = [&](const std::string& why) { return Error(path + ": " + what + " " + why); };
  auto check = [&](const struct stat& st) {
    if (!S_ISREG(st.st_mode)) throw fail(std::string("is ") + kind_of(st.st_mode) + ", not a regular file");
    if (static_cast<uintmax_t>(st.st_size) > max_bytes)
      throw fail("is " + byte_text(static_cast<size_t>(st.st_size)) + ", over the limit of " +
                 byte_text(max_bytes));
  };
  struct stat st {};
  // stat before open: opening a FIFO or a device can block or have side effects.
  if (::stat(path.c_str(), &st) != 0) {
    const int err = errno;
    if (err == ENOENT || err == ENOTDIR || err == ELOOP) throw fail("not found");
    throw fail(std::string("cannot be read (") + std::strerror(err) + ")");
  }
  check(st);
  // O_NONBLOCK: should the path have become a FIFO since the stat, open must not wait for a writer.
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) throw fail(std::string("cannot be read (") + std::strerror(errno) + ")");
  FdCloser closer{fd};
  if (::fstat(fd, &st) != 0) throw fail(std::string("cannot be read (") + std::strerror(errno) + ")");
  check(st);
  std::string out;
  out.reserve(static_cast<size_t>(st.st_size));
  char buffer[1 << 16];
  for (;;) {
    const ssize_t n = ::read(fd, buffer, sizeof buffer);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw fail(std::string("cannot be read (") + std::strerror(errno) + ")");
    if (n == 0) break;
    // The file may grow while it is read (or st_size may be 0, as in /proc): cap what is read.
    if (out.size() + static_cast<size_t>(n) > max_bytes)
      throw fail("is over the limit of " + byte_text(max_bytes));
    out.append(buffer, static_cast<size_t>(n));
  }
  return out;
}

std::string read_file(const std::string& path) {
  return read_regular_file(path, std::numeric_limits<size_t>::max());
}

nlohmann::json read_json_file(const std::string& path, size_t max_bytes) {
  const std::string text = read_regular_file(path, max_bytes, "JSON file");
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    // e.what() is one line ("[json.exception.parse_error.101] parse error at line 3, ...").
    throw Error(path + ": malformed JSON (" + std::string(e.what()) + ")");
  }
}

}  // namespace erlvlm
