#pragma once
// Test support: what a full disk does to a writer, without a special mount. RLIMIT_FSIZE caps the size
// of any file this process writes; with SIGXFSZ ignored, a write past the cap fails with EFBIG ("File too
// large") instead of killing the process, the same path through the code as ENOSPC on a full disk.
// Lower it only in a child process: a gtest death test in the "threadsafe" style, which re-executes the
// test binary, so the child holds no half-taken lock of another thread (TBB, HDF5).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/resource.h>

#include <cstdio>
#include <cstdlib>
#include <string>

namespace mb::test {

inline void limitFileSize(rlim_t bytes) {
  ::signal(SIGXFSZ, SIG_IGN);
  rlimit rl{};
  if (::getrlimit(RLIMIT_FSIZE, &rl) != 0) std::abort();
  rl.rlim_cur = bytes;
  if (::setrlimit(RLIMIT_FSIZE, &rl) != 0) std::abort();
}

/// Ends the child: prints `message` (what the parent's EXPECT_EXIT matches) and exits 0 if `ok`, else 1.
/// std::exit, not _Exit: the libraries' exit handlers run as they do when the command ends (HDF5's used
/// to crash there after a failed close).
[[noreturn]] inline void finishChild(bool ok, const std::string& message) {
  std::fprintf(stderr, "%s\n", message.c_str());
  std::fflush(stderr);
  std::exit(ok ? 0 : 1);
}

}  // namespace mb::test
