#include "engine/io/atomic_file.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <fstream>
#include <thread>

#include "tests/support/file_size_limit.h"

namespace fs = std::filesystem;

namespace {

/// A fresh, empty directory per test.
fs::path freshDir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("mb_atomic_" + std::to_string(::getpid()) + "_" + name);
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

std::vector<std::string> listDir(const fs::path& d) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(d)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

}  // namespace

TEST(AtomicFile, WritesLandExactlyAndLeaveNoTemporary) {
  const fs::path d = freshDir("land");
  const std::string bytes("binary\0data\xff\n", 14);
  mb::writeFileAtomic(d / "a.bin", bytes);
  EXPECT_EQ(mb::readFile(d / "a.bin"), bytes);
  EXPECT_EQ(listDir(d), std::vector<std::string>{"a.bin"});
  mb::writeFileAtomic(d / "empty", "");
  EXPECT_EQ(mb::readFile(d / "empty"), "");
  fs::remove_all(d);
}

TEST(AtomicFile, TemporaryIsHiddenInTheSameDirectory) {
  const fs::path tmp = mb::atomicTempPath("/some/dir/frame.0001.vdb");
  EXPECT_EQ(tmp.parent_path(), fs::path("/some/dir"));
  EXPECT_EQ(tmp.filename().string(), ".frame.0001.vdb.tmp." + std::to_string(::getpid()));
}

TEST(AtomicFile, ThrowingWriterLeavesNoFileAndNoTemporary) {
  const fs::path d = freshDir("throw");
  EXPECT_THROW(mb::commitAtomic(d / "x.dat",
                                [](const fs::path& tmp) {
                                  std::ofstream(tmp) << "half written";
                                  throw std::runtime_error("writer failed");
                                }),
               std::runtime_error);
  EXPECT_TRUE(listDir(d).empty());
  fs::remove_all(d);
}

TEST(AtomicFile, ThrowingWriterKeepsTheOldFile) {
  const fs::path d = freshDir("keep");
  mb::writeFileAtomic(d / "x.dat", "old contents");
  EXPECT_THROW(mb::commitAtomic(d / "x.dat",
                                [](const fs::path& tmp) {
                                  std::ofstream(tmp) << "new but broken";
                                  throw std::logic_error("boom");
                                }),
               std::logic_error);
  EXPECT_EQ(mb::readFile(d / "x.dat"), "old contents");
  EXPECT_EQ(listDir(d), std::vector<std::string>{"x.dat"});
  fs::remove_all(d);
}

TEST(AtomicFile, WriterThatCreatesNothingIsAnError) {
  const fs::path d = freshDir("nothing");
  EXPECT_THROW(mb::commitAtomic(d / "x.dat", [](const fs::path&) {}), mb::IoError);
  EXPECT_TRUE(listDir(d).empty());
  fs::remove_all(d);
}

TEST(AtomicFile, ErrorsNameThePath) {
  const fs::path d = freshDir("errors");
  try {
    mb::readFile(d / "missing.txt");
    FAIL() << "no exception";
  } catch (const mb::IoError& e) {
    EXPECT_NE(std::string(e.what()).find((d / "missing.txt").string()), std::string::npos) << e.what();
    EXPECT_EQ(e.path, d / "missing.txt");
  }
  try {
    mb::writeFileAtomic(d / "no_such_dir" / "f.txt", "x");
    FAIL() << "no exception";
  } catch (const mb::IoError& e) {
    EXPECT_NE(std::string(e.what()).find("no_such_dir"), std::string::npos) << e.what();
  }
  EXPECT_THROW(mb::readFile(d), mb::IoError);  // a directory is not a file
  fs::remove_all(d);
}

// A reader that polls the file while it is replaced over and over must only ever see one complete
// version or the other: an in-place rewrite (truncate, then write) would show empty or mixed contents.
TEST(AtomicFile, OverwriteIsAtomicForConcurrentReaders) {
  const fs::path d = freshDir("race");
  const fs::path f = d / "state.txt";
  const std::string a(100000, 'a'), b(30000, 'b');
  mb::writeFileAtomic(f, a);
  std::atomic<bool> done{false};
  std::atomic<int> reads{0}, bad{0};
  std::thread reader([&] {
    while (!done.load()) {
      const std::string s = mb::readFile(f);  // never missing: rename replaces, it does not unlink first
      if (s != a && s != b) ++bad;
      ++reads;
    }
  });
  for (int i = 0; i < 150; ++i) mb::writeFileAtomic(f, (i % 2) ? a : b);
  done = true;
  reader.join();
  EXPECT_EQ(bad.load(), 0) << "of " << reads.load() << " reads";
  EXPECT_GT(reads.load(), 0);
  EXPECT_EQ(mb::readFile(f), a);
  EXPECT_EQ(listDir(d), std::vector<std::string>{"state.txt"});
  fs::remove_all(d);
}

// A write past the file-size limit (EFBIG, as a full disk's ENOSPC): IoError naming the path and the
// cause, the old file as it was, no temporary left. stats.jsonl, last_frame, scene.json and the PLY
// frames are all written through writeFileAtomic.
TEST(AtomicFile, AWritePastTheFileSizeLimitFailsNamingThePathAndKeepsTheOldFile) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  const fs::path d = freshDir("efbig");
  mb::writeFileAtomic(d / "stats.jsonl", "old\n");
  EXPECT_EXIT(
      {
        mb::test::limitFileSize(4096);
        std::string message = "no IoError";
        bool kept = false;
        try {
          mb::writeFileAtomic(d / "stats.jsonl", std::string(100'000, 'x'));
        } catch (const mb::IoError& e) {
          message = e.what();
          kept = mb::readFile(d / "stats.jsonl") == "old\n" && listDir(d) == std::vector<std::string>{"stats.jsonl"};
        }
        fs::remove_all(d);
        mb::test::finishChild(kept, message + (kept ? " [old file kept, no temporary]" : " [old file or temporary wrong]"));
      },
      ::testing::ExitedWithCode(0), "stats\\.jsonl: write failed: File too large \\[old file kept, no temporary\\]");
  fs::remove_all(d);
}
