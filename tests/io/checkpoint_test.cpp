#include "engine/io/checkpoint.h"

#include <gtest/gtest.h>
#include <hdf5.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <random>
#include <string>

#include "engine/io/atomic_file.h"
#include "tests/support/file_size_limit.h"

namespace fs = std::filesystem;

namespace {

fs::path freshDir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("mb_ckpt_" + std::to_string(::getpid()) + "_" + name);
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

/// Random bit patterns, rejecting NaN (NaN payloads survive HDF5 too, but the brief's state is NaN-free).
float randomFloat(std::mt19937& rng) {
  for (;;) {
    const std::uint32_t bits = rng();
    float f;
    std::memcpy(&f, &bits, 4);
    if (!std::isnan(f)) return f;
  }
}

mb::StateArchive bigSample() {
  std::mt19937 rng(2024);
  mb::StateArchive s;
  auto& u = s.f32["fluid/velocity/u"];
  u.resize(70'000);
  for (float& x : u) x = randomFloat(rng);
  s.f32["fluid/specials"] = {0.0f, -0.0f, std::numeric_limits<float>::denorm_min(), -std::numeric_limits<float>::max(),
                             std::numeric_limits<float>::infinity(), -std::numeric_limits<float>::infinity(), 1e-30f};
  s.f32["empty_f32"] = {};
  auto& d = s.f64["solids/bunny/nodes/x"];
  d.resize(5'000);
  for (double& x : d) {
    std::uint64_t bits = (std::uint64_t(rng()) << 32) | rng();
    std::memcpy(&x, &bits, 8);
    if (std::isnan(x)) x = 1.0;
  }
  s.f64["empty_f64"] = {};
  s.f64["time"] = {0.1 + 0.2};
  s.i64["fluid/shape"] = {20, 16, 12};
  s.i64["extremes"] = {std::numeric_limits<std::int64_t>::min(), -1, 0, std::numeric_limits<std::int64_t>::max()};
  s.i64["empty_i64"] = {};
  auto& k = s.u8["fluid/cell_kind"];
  k.resize(3'001);
  for (auto& x : k) x = std::uint8_t(rng());
  s.u8["empty_u8"] = {};
  const std::string longName = "very/deeply/nested/group/path/with/a/rather_long_dataset_name_" + std::string(150, 'x');
  s.f32[longName] = {1.0f, 2.0f};
  s.text["scene"] = "{\n  \"name\": \"candle\", \"unicode\": \"\xc3\xa9\xe2\x82\xac\"\n}\n";
  s.text["binary_text"] = std::string("a\0b\0\0", 5);
  s.text["trailing_zeros"] = std::string("abc\0\0", 5);
  s.text["empty_text"] = "";
  return s;
}

void expectThrowsNaming(const std::function<void()>& f, const fs::path& p, const std::string& alsoContains = "") {
  try {
    f();
    ADD_FAILURE() << "no IoError";
  } catch (const mb::IoError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(p.string()), std::string::npos) << what;
    if (!alsoContains.empty()) {
      EXPECT_NE(what.find(alsoContains), std::string::npos) << what;
    }
  }
}

}  // namespace

TEST(Checkpoint, RoundTripIsBitForBit) {
  const fs::path d = freshDir("roundtrip");
  const mb::StateArchive s = bigSample();
  mb::writeCheckpoint(d / "state.0001.h5", s);
  const mb::StateArchive r = mb::readCheckpoint(d / "state.0001.h5");
  EXPECT_EQ(mb::describeDifference(s, r), "");
  EXPECT_EQ(r.entryCount(), s.entryCount());
  EXPECT_EQ(r.text.at("binary_text").size(), 5u);
  EXPECT_EQ(r.text.at("trailing_zeros"), std::string("abc\0\0", 5));
  EXPECT_EQ(r.hash(), s.hash());
  // Only the final file is left in the directory.
  int files = 0;
  for (const auto& e : fs::directory_iterator(d)) { (void)e; ++files; }
  EXPECT_EQ(files, 1);
  fs::remove_all(d);
}

TEST(Checkpoint, CompressedRoundTripIsBitForBit) {
  const fs::path d = freshDir("gzip");
  mb::StateArchive s = bigSample();
  s.f32["smooth"].assign(500'000, 0.25f);  // compressible, spans chunks
  mb::CheckpointOptions opt;
  opt.compress = true;
  mb::writeCheckpoint(d / "c.h5", s, opt);
  mb::writeCheckpoint(d / "u.h5", s);
  EXPECT_LT(fs::file_size(d / "c.h5"), fs::file_size(d / "u.h5"));
  EXPECT_EQ(mb::describeDifference(s, mb::readCheckpoint(d / "c.h5")), "");
  fs::remove_all(d);
}

TEST(Checkpoint, OverwriteReplacesTheOldCheckpoint) {
  const fs::path d = freshDir("overwrite");
  mb::StateArchive a, b;
  a.f32["x"] = {1, 2, 3};
  b.i64["y"] = {4};
  mb::writeCheckpoint(d / "s.h5", a);
  mb::writeCheckpoint(d / "s.h5", b);
  EXPECT_EQ(mb::describeDifference(b, mb::readCheckpoint(d / "s.h5")), "");
  fs::remove_all(d);
}

TEST(Checkpoint, ReadingIntoAnArchiveReusesItsBuffersAndDropsStaleEntries) {
  const fs::path d = freshDir("into");
  const mb::StateArchive s = bigSample();
  mb::writeCheckpoint(d / "s.h5", s);
  mb::StateArchive into;
  into.f32["fluid/velocity/u"].assign(70'000, 9.0f);  // same name, kind and size: buffer reused
  const float* before = into.f32["fluid/velocity/u"].data();
  into.f32["stale"] = {1, 2};                           // not in the file
  into.f32["time"] = {3};                               // in the file, but as f64
  into.text["scene"] = "old scene";
  mb::readCheckpoint(d / "s.h5", into);
  EXPECT_EQ(mb::describeDifference(s, into), "");
  EXPECT_EQ(into.f32.at("fluid/velocity/u").data(), before);
  fs::remove_all(d);
}

TEST(Checkpoint, MissingGarbageAndTruncatedFilesThrowNamingThePath) {
  const fs::path d = freshDir("bad");
  expectThrowsNaming([&] { mb::readCheckpoint(d / "missing.h5"); }, d / "missing.h5");

  mb::writeFileAtomic(d / "garbage.h5", std::string(4096, '\x5a'));
  expectThrowsNaming([&] { mb::readCheckpoint(d / "garbage.h5"); }, d / "garbage.h5");

  mb::writeCheckpoint(d / "good.h5", bigSample());
  const std::string bytes = mb::readFile(d / "good.h5");
  mb::writeFileAtomic(d / "truncated.h5", bytes.substr(0, bytes.size() / 2));
  expectThrowsNaming([&] { mb::readCheckpoint(d / "truncated.h5"); }, d / "truncated.h5");
  fs::remove_all(d);
}

// A flipped bit inside the raw data is not an HDF5 format error; the stored state hash catches it.
TEST(Checkpoint, CorruptedValuesAreDetectedByTheStoredHash) {
  const fs::path d = freshDir("bitrot");
  mb::StateArchive s;
  const std::vector<float> marker = {1234.5f, -8765.25f, 3.0e7f, 42.0f};
  s.f32["marker"] = marker;
  s.f32["other"].assign(1000, 1.0f);
  mb::writeCheckpoint(d / "s.h5", s);
  std::string bytes = mb::readFile(d / "s.h5");
  const std::string pattern(reinterpret_cast<const char*>(marker.data()), marker.size() * 4);
  const std::size_t at = bytes.find(pattern);
  ASSERT_NE(at, std::string::npos) << "contiguous little-endian data expected in the file";
  bytes[at + 5] ^= 0x10;
  mb::writeFileAtomic(d / "s.h5", bytes);
  expectThrowsNaming([&] { mb::readCheckpoint(d / "s.h5"); }, d / "s.h5", "hash");
  fs::remove_all(d);
}

// Found while writing the checkpoint fuzzer (tests/fuzz/checkpoint_fuzz.cpp): a dataset's extent is read
// from the file and was allocated as claimed, so a corrupt extent threw std::bad_alloc (not an IoError:
// --resume did not fall back) or allocated gigabytes before the read failed. A flipped extent is now caught
// by HDF5's metadata checksum; a file whose metadata is consistent but claims more than it stores (made
// here with HDF5 itself: a chunked dataset of 2^40 or 2^28 floats with no chunk written) by the reader's
// check of the claim against the stored bytes.
TEST(Checkpoint, ADatasetWhoseExtentClaimsMoreThanTheFileHoldsIsAnIoErrorNamingIt) {
  const fs::path d = freshDir("claim");
  mb::StateArchive s;
  s.f32["claim"].assign(12345, 1.0f);
  mb::writeCheckpoint(d / "s.h5", s);
  const std::string bytes = mb::readFile(d / "s.h5");
  // The dataspace message holds the extent (and the same maximum extent) as 8-byte little-endian counts.
  const auto pattern = [](std::uint64_t v) { return std::string(reinterpret_cast<const char*>(&v), 8); };
  for (const std::uint64_t claim : {std::uint64_t(1) << 40, std::uint64_t(1) << 28}) {
    std::string patched = bytes;
    int replaced = 0;
    for (std::size_t at = patched.find(pattern(12345)); at != std::string::npos; at = patched.find(pattern(12345), at + 8)) {
      patched.replace(at, 8, pattern(claim));
      ++replaced;
    }
    ASSERT_GE(replaced, 1) << "the extent 12345 should appear in the file as an 8-byte count";
    mb::writeFileAtomic(d / "patched.h5", patched);
    expectThrowsNaming([&] { mb::readCheckpoint(d / "patched.h5"); }, d / "patched.h5", "checksum");

    const fs::path crafted = d / "crafted.h5";
    {
      const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
      H5Pset_libver_bounds(fapl, H5F_LIBVER_V18, H5F_LIBVER_LATEST);
      const hid_t file = H5Fcreate(crafted.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl);
      ASSERT_GE(file, 0);
      const std::int64_t version = 2;
      const std::uint64_t hash = 0;
      const hid_t scalar = H5Screate(H5S_SCALAR);
      const hid_t va = H5Acreate2(file, "meltburn_checkpoint", H5T_STD_I64LE, scalar, H5P_DEFAULT, H5P_DEFAULT);
      H5Awrite(va, H5T_NATIVE_INT64, &version);
      const hid_t ha = H5Acreate2(file, "state_hash", H5T_STD_U64LE, scalar, H5P_DEFAULT, H5P_DEFAULT);
      H5Awrite(ha, H5T_NATIVE_UINT64, &hash);
      const hsize_t extent = claim, chunk = 1024;
      const hid_t space = H5Screate_simple(1, &extent, &extent);
      const hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
      H5Pset_chunk(dcpl, 1, &chunk);
      const hid_t ds = H5Dcreate2(file, "claim", H5T_IEEE_F32LE, space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
      ASSERT_GE(ds, 0);
      for (hid_t a : {va, ha}) H5Aclose(a);
      H5Dclose(ds);
      H5Pclose(dcpl);
      for (hid_t sp : {space, scalar}) H5Sclose(sp);
      H5Fclose(file);
      H5Pclose(fapl);
    }
    ASSERT_LT(fs::file_size(crafted), 100'000u);
    expectThrowsNaming([&] { mb::readCheckpoint(crafted); }, crafted, "dataset 'claim': claims");
  }
  fs::remove_all(d);
}

// Inputs the checkpoint fuzzer (tests/fuzz/checkpoint_fuzz.cpp) stopped on, kept in
// tests/fuzz/regressions/checkpoint/: each must be refused with an IoError naming the file. One makes
// HDF5 itself ask malloc for 2^59 bytes for a corrupt object header; glibc refuses, HDF5 reports it, and
// readCheckpoint throws (under ASan this needs allocator_may_return_null=1, which scripts/sanitize.sh and
// scripts/fuzz.sh set, so that malloc fails as it does in production instead of aborting). Another makes
// HDF5 read past an attribute name that is not NUL-terminated (tests/sanitize/asan.supp says why that
// report is HDF5's); the normal build refuses it like any corrupt file.
TEST(Checkpoint, CorruptFilesFoundByFuzzingAreRefusedWithAnIoError) {
  const fs::path dir = fs::path(MELTBURN_SOURCE_DIR) / "tests/fuzz/regressions/checkpoint";
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    ++files;
    expectThrowsNaming([&] { mb::readCheckpoint(e.path()); }, e.path());
  }
  EXPECT_GE(files, 1) << "no inputs in " << dir;
}

// The writer uses HDF5's 1.8 format (superblock version 2, checksummed metadata) and the reader refuses
// anything older before walking it: hdf5_2gib_rss.h5, a corrupt old-format file checkpoint_fuzz found, made
// HDF5's symbol-table walk hold 2.5 GB before it failed; it is now an IoError from its superblock alone.
TEST(Checkpoint, OnlyFilesWithMetadataChecksumsAreWalked) {
  const fs::path d = freshDir("superblock");
  mb::StateArchive s;
  s.f32["fluid/LiquidParticles/position"] = {0.25f, 0.5f, 0.75f};
  s.i64["frame"] = {3};
  mb::writeCheckpoint(d / "state.h5", s);
  {
    std::ifstream in(d / "state.h5", std::ios::binary);
    char head[9] = {};
    in.read(head, 9);
    ASSERT_EQ(std::memcmp(head, "\x89HDF\r\n\x1a\n", 8), 0) << "no HDF5 signature at offset 0";
    EXPECT_GE(int(head[8]), 2) << "superblock version";
  }
  EXPECT_EQ(mb::describeDifference(mb::readCheckpoint(d / "state.h5"), s), "");
  const fs::path old = fs::path(MELTBURN_SOURCE_DIR) / "tests/fuzz/regressions/checkpoint/hdf5_2gib_rss.h5";
  expectThrowsNaming([&] { mb::readCheckpoint(old); }, old, "superblock version 0");
  fs::remove_all(d);
}

// Found by the ASan pass (scripts/sanitize.sh): AWritePastTheFileSizeLimitFailsNamingTheFileAndKeepsTheOldOne
// died with SIGSEGV in H5F__close_cb after its IoError. HDF5's C++ library, once loaded, calls H5close from
// its own static destructor (H5::H5Library::termH5cpp), which closes the file whose H5Fclose failed;
// H5dont_atexit stops only the C library's handler. The engine uses the C API alone, and g++'s --as-needed
// had hidden the problem by dropping the unused library; clang's link keeps it. It is no longer linked.
TEST(Checkpoint, TheHdf5CppLibraryIsNotLoaded) {
  std::ifstream maps("/proc/self/maps");
  ASSERT_TRUE(maps) << "cannot read /proc/self/maps";
  bool c = false, cpp = false;
  for (std::string line; std::getline(maps, line);) {
    const std::size_t at = line.find("libhdf5");
    if (at == std::string::npos) continue;
    (line.find("cpp", at) != std::string::npos ? cpp : c) = true;
  }
  EXPECT_TRUE(c) << "the HDF5 C library should be mapped (the engine links it)";
  EXPECT_FALSE(cpp) << "HDF5's C++ library is mapped: its exit-time H5close crashes on a file whose close failed";
}

TEST(Checkpoint, ConflictingNamesAreRefusedBeforeWriting) {
  const fs::path d = freshDir("names");
  mb::StateArchive groupClash;
  groupClash.f32["fluid/u"] = {1};
  groupClash.f32["fluid/u/extra"] = {2};
  expectThrowsNaming([&] { mb::writeCheckpoint(d / "a.h5", groupClash); }, d / "a.h5", "fluid/u");
  mb::StateArchive kindClash;
  kindClash.f32["t"] = {1};
  kindClash.f64["t"] = {1};
  expectThrowsNaming([&] { mb::writeCheckpoint(d / "b.h5", kindClash); }, d / "b.h5", "'t'");
  mb::StateArchive badPart;
  badPart.u8["a//b"] = {1};
  expectThrowsNaming([&] { mb::writeCheckpoint(d / "c.h5", badPart); }, d / "c.h5", "a//b");
  EXPECT_TRUE(fs::is_empty(d));
  fs::remove_all(d);
}

// A checkpoint that does not fit under the file-size limit (EFBIG, as a full disk): IoError naming the
// checkpoint and the system's cause, the previous checkpoint of that name intact, no temporary left.
TEST(Checkpoint, AWritePastTheFileSizeLimitFailsNamingTheFileAndKeepsTheOldOne) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  const fs::path d = freshDir("efbig");
  mb::StateArchive small;
  small.f32["x"] = {1, 2, 3};
  mb::writeCheckpoint(d / "state.0003.h5", small);
  EXPECT_EXIT(
      {
        mb::test::limitFileSize(16384);  // bigSample() is about 330 KB
        std::string message = "no IoError";
        bool kept = false;
        try {
          mb::writeCheckpoint(d / "state.0003.h5", bigSample());
        } catch (const mb::IoError& e) {
          message = e.what();
          std::size_t entries = 0;
          for (const auto& entry : fs::directory_iterator(d)) entries += entry.path().filename() == "state.0003.h5" ? 1 : 100;
          kept = entries == 1 && mb::describeDifference(mb::readCheckpoint(d / "state.0003.h5"), small).empty();
        }
        fs::remove_all(d);
        mb::test::finishChild(kept, message + (kept ? " [old checkpoint kept, no temporary]" : " [old checkpoint or temporary wrong]"));
      },
      ::testing::ExitedWithCode(0), "state\\.0003\\.h5: .*File too large.*\\[old checkpoint kept, no temporary\\]");
  fs::remove_all(d);
}
