#include "engine/io/atomic_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <system_error>

namespace mb {
namespace fs = std::filesystem;

namespace {

std::string errnoText(const char* what) { return std::string(what) + " failed: " + std::strerror(errno); }

/// Opens `p` with `flags`, fsyncs it and closes it. Directories are opened read-only, which Linux allows
/// to fsync: that makes the rename itself durable, not only the file's contents.
void fsyncPath(const fs::path& p, int flags) {
  const int fd = ::open(p.c_str(), flags | O_CLOEXEC);
  if (fd < 0) throw IoError(p, errnoText("open for fsync"));
  if (::fsync(fd) != 0) {
    const std::string msg = errnoText("fsync");
    ::close(fd);
    throw IoError(p, msg);
  }
  // NFS and some FUSE file systems report deferred write errors at close, even after fsync.
  if (::close(fd) != 0) throw IoError(p, errnoText("close after fsync"));
}

}  // namespace

fs::path atomicTempPath(const fs::path& finalPath) {
  const fs::path dir = finalPath.parent_path();
  const std::string name = "." + finalPath.filename().string() + ".tmp." + std::to_string(::getpid());
  return dir.empty() ? fs::path(name) : dir / name;
}

void commitAtomic(const fs::path& finalPath, const std::function<void(const fs::path& tmp)>& writer) {
  if (finalPath.filename().empty()) throw IoError(finalPath, "not a file name");
  const fs::path tmp = atomicTempPath(finalPath);
  try {
    writer(tmp);
    std::error_code ec;
    if (!fs::is_regular_file(tmp, ec)) throw IoError(finalPath, "the writer did not create " + tmp.string());
    fsyncPath(tmp, O_RDONLY);
    if (::rename(tmp.c_str(), finalPath.c_str()) != 0) throw IoError(finalPath, errnoText("rename"));
  } catch (...) {
    std::error_code ec;
    fs::remove(tmp, ec);  // best effort; the original exception is what matters
    throw;
  }
  const fs::path dir = finalPath.parent_path().empty() ? fs::path(".") : finalPath.parent_path();
  fsyncPath(dir, O_RDONLY | O_DIRECTORY);
}

void writeFileAtomic(const fs::path& path, std::string_view bytes) {
  commitAtomic(path, [&](const fs::path& tmp) {
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) throw IoError(path, errnoText(("create " + tmp.string()).c_str()));
    const char* p = bytes.data();
    std::size_t left = bytes.size();
    while (left > 0) {
      const ssize_t n = ::write(fd, p, left);
      if (n < 0) {
        if (errno == EINTR) continue;
        const std::string msg = errnoText("write");
        ::close(fd);
        throw IoError(path, msg);
      }
      p += n;
      left -= std::size_t(n);
    }
    if (::close(fd) != 0) throw IoError(path, errnoText("close"));
  });
}

std::string readFile(const fs::path& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw IoError(path, errnoText("open"));
  struct stat st {};
  if (::fstat(fd, &st) != 0) {
    const std::string msg = errnoText("stat");
    ::close(fd);
    throw IoError(path, msg);
  }
  if (S_ISDIR(st.st_mode)) {
    ::close(fd);
    throw IoError(path, "is a directory");
  }
  std::string out;
  out.reserve(std::size_t(st.st_size));
  char buf[1 << 16];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0) {
      if (errno == EINTR) continue;
      const std::string msg = errnoText("read");
      ::close(fd);
      throw IoError(path, msg);
    }
    if (n == 0) break;
    out.append(buf, std::size_t(n));
  }
  ::close(fd);
  return out;
}

}  // namespace mb
