#include "erlvlm/reward/archive_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

#include "erlvlm/core/error.h"

namespace erlvlm::reward {

void save_archive_file(torch::serialize::OutputArchive& archive, const std::string& path) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw Error("cannot write " + tmp + ": " + std::strerror(errno));
  // The writer reports every byte as written, so libtorch never throws; the first failure is
  // kept and raised once the archive is done.
  int failure = 0;
  archive.save_to([&](const void* data, size_t size) -> size_t {
    const char* p = static_cast<const char*>(data);
    for (size_t left = size; left > 0 && failure == 0;) {
      const ssize_t n = ::write(fd, p, left);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        failure = n < 0 ? errno : ENOSPC;
        break;
      }
      p += n, left -= static_cast<size_t>(n);
    }
    return size;
  });
  if (::close(fd) != 0 && failure == 0) failure = errno;
  if (failure != 0) {
    ::unlink(tmp.c_str());
    throw Error("cannot write " + path + ": " + std::strerror(failure) + (failure == ENOSPC ? " (disk full)" : ""));
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw Error("cannot move " + tmp + " to " + path + ": " + std::strerror(err));
  }
}

void load_archive_file(torch::serialize::InputArchive& archive, const std::string& path) {
  try {
    archive.load_from(path);
  } catch (const c10::Error&) {
    throw Error(path + ": unreadable (truncated or not written by erlvlm)");
  }
}

}  // namespace erlvlm::reward
