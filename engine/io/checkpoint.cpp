// HDF5 lives in this file only (ENVIRONMENT.md: third-party headers stay out of engine headers).
#include "engine/io/checkpoint.h"

#include <hdf5.h>

#include <algorithm>
#include <cstdint>
#include <limits>
#include <mutex>
#include <set>
#include <string>
#include <vector>

#include "engine/io/atomic_file.h"

namespace mb {
namespace fs = std::filesystem;

namespace {

// 2: particle positions and spray velocities are 3N-float arrays ("position", "velocity"), and the file
// carries HDF5's metadata checksums (below).
constexpr int kFormatVersion = 2;
// Superblock version 2 and later come with the 1.8 file format, whose superblock, object headers, heaps and
// B-trees carry checksums, so HDF5 itself refuses corrupt metadata. Older files use symbol-table groups
// without them: on one such corrupt file (tests/fuzz/regressions/checkpoint/hdf5_2gib_rss.h5) HDF5's group
// walk kept 80 million cache allocations live (2.5 GB) before failing. Our writer never makes them.
constexpr unsigned kMinSuperblockVersion = 2;
constexpr const char* kVersionAttr = "meltburn_checkpoint";
constexpr const char* kHashAttr = "state_hash";
constexpr const char* kLengthAttr = "length";

/// The Debian HDF5 build is not thread-safe; every call into the library holds this.
std::mutex& h5Mutex() {
  static std::mutex m;
  // HDF5 closes whatever is still open at exit. A file whose H5Fclose failed (its last flush hit a full
  // disk or the file-size limit) stays registered half torn down, and that exit-time close crashed the
  // command with SIGSEGV (H5F__close_cb, HDF5 1.10.8) after it had reported the error. Nothing of ours is
  // open at exit, so the handler is turned off; it has to be before the library's first call.
  static const bool noExitHandler = (H5dont_atexit(), true);
  (void)noExitHandler;
  return m;
}

/// Closes an HDF5 identifier when it goes out of scope.
class H5Id {
 public:
  using Closer = herr_t (*)(hid_t);
  H5Id(hid_t id, Closer close) : id_(id), close_(close) {}
  H5Id(const H5Id&) = delete;
  H5Id& operator=(const H5Id&) = delete;
  ~H5Id() { reset(); }
  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }
  /// Closes now and reports whether the library accepted it (file close flushes, so it can fail).
  bool reset() {
    bool ok = true;
    if (id_ >= 0) ok = close_(id_) >= 0;
    id_ = -1;
    return ok;
  }

 private:
  hid_t id_;
  Closer close_;
};

/// Turns HDF5's error stack into one line: the outermost and the innermost message (the API call that
/// failed and the deepest reason), then clears the stack.
std::string h5Cause() {
  std::vector<std::string> msgs;
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_DOWNWARD,
      [](unsigned, const H5E_error2_t* e, void* data) -> herr_t {
        if (e->desc && *e->desc) static_cast<std::vector<std::string>*>(data)->push_back(e->desc);
        return 0;
      },
      &msgs);
  H5Eclear2(H5E_DEFAULT);
  // The driver's messages carry ctime()'s newline ("time = Fri Dec 18 13:51:53 2026\n, filename = ..."):
  // the CLI prints one line per error.
  for (std::string& m : msgs) std::replace(m.begin(), m.end(), '\n', ' ');
  if (msgs.empty()) return "HDF5 error";
  if (msgs.size() == 1) return msgs.front();
  return msgs.front() + " (" + msgs.back() + ")";
}

[[noreturn]] void fail(const fs::path& p, const std::string& what) { throw IoError(p, what + ": " + h5Cause()); }

/// The HDF5 types of each entry kind: little-endian in the file, native in memory.
template <class T> struct H5Types;
template <> struct H5Types<float> {
  static hid_t file() { return H5T_IEEE_F32LE; }
  static hid_t mem() { return H5T_NATIVE_FLOAT; }
};
template <> struct H5Types<double> {
  static hid_t file() { return H5T_IEEE_F64LE; }
  static hid_t mem() { return H5T_NATIVE_DOUBLE; }
};
template <> struct H5Types<std::int64_t> {
  static hid_t file() { return H5T_STD_I64LE; }
  static hid_t mem() { return H5T_NATIVE_INT64; }
};
template <> struct H5Types<std::uint8_t> {
  static hid_t file() { return H5T_STD_U8LE; }
  static hid_t mem() { return H5T_NATIVE_UINT8; }
};

/// Checks that every name can be an HDF5 path and that the names do not collide (see the header).
void validateNames(const fs::path& path, const StateArchive& s) {
  std::set<std::string> all;
  auto add = [&](const char* kind, const std::string& name) {
    const auto bad = [&](const std::string& why) {
      throw IoError(path, std::string("entry ") + kind + " '" + name + "': " + why);
    };
    if (name.empty()) bad("empty name");
    std::size_t start = 0;
    for (;;) {
      const std::size_t slash = name.find('/', start);
      const std::string comp = name.substr(start, slash == std::string::npos ? std::string::npos : slash - start);
      if (comp.empty() || comp == "." || comp == "..")
        bad("every '/'-separated part of a name must be non-empty and not '.' or '..'");
      if (slash == std::string::npos) break;
      start = slash + 1;
    }
    if (!all.insert(name).second) bad("the same name is used by another entry");
  };
  for (const auto& e : s.f32) add("f32", e.first);
  for (const auto& e : s.f64) add("f64", e.first);
  for (const auto& e : s.i64) add("i64", e.first);
  for (const auto& e : s.u8) add("u8", e.first);
  for (const auto& e : s.text) add("text", e.first);
  for (const std::string& name : all) {
    for (std::size_t slash = name.find('/'); slash != std::string::npos; slash = name.find('/', slash + 1))
      if (all.count(name.substr(0, slash)))
        throw IoError(path, "entry '" + name.substr(0, slash) + "' is also a group of entry '" + name + "'");
  }
}

template <class T>
void writeArray(const fs::path& path, hid_t file, hid_t lcpl, const std::string& name, const std::vector<T>& v,
                const CheckpointOptions& opt) {
  const hsize_t n = v.size();
  H5Id space(H5Screate_simple(1, &n, nullptr), H5Sclose);
  if (!space.valid()) fail(path, "dataspace for '" + name + "'");
  H5Id dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose);
  if (opt.compress && n > 0) {
    // ~1 MiB chunks: large enough for the deflate filter to pay, small enough to stream.
    const hsize_t chunk = std::min<hsize_t>(n, std::max<hsize_t>(1, (hsize_t(1) << 20) / sizeof(T)));
    if (H5Pset_chunk(dcpl.get(), 1, &chunk) < 0 || H5Pset_shuffle(dcpl.get()) < 0 ||
        H5Pset_deflate(dcpl.get(), unsigned(std::clamp(opt.gzipLevel, 1, 9))) < 0)
      fail(path, "compression settings for '" + name + "'");
  }
  H5Id ds(H5Dcreate2(file, name.c_str(), H5Types<T>::file(), space.get(), lcpl, dcpl.get(), H5P_DEFAULT),
          H5Dclose);
  if (!ds.valid()) fail(path, "create dataset '" + name + "'");
  if (n > 0 && H5Dwrite(ds.get(), H5Types<T>::mem(), H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0)
    fail(path, "write dataset '" + name + "'");
}

void writeInt64Attr(const fs::path& path, hid_t obj, const char* attr, hid_t fileType, hid_t memType,
                    const void* value) {
  H5Id space(H5Screate(H5S_SCALAR), H5Sclose);
  H5Id a(H5Acreate2(obj, attr, fileType, space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (!a.valid() || H5Awrite(a.get(), memType, value) < 0) fail(path, std::string("write attribute ") + attr);
}

void writeText(const fs::path& path, hid_t file, hid_t lcpl, const std::string& name, const std::string& s) {
  // Fixed-length, NULL-padded: the bytes are stored as they are, embedded zeros included. HDF5 does not
  // allow a zero-sized string type, so the empty string is one padding byte with length 0.
  H5Id type(H5Tcopy(H5T_C_S1), H5Tclose);
  const std::size_t size = std::max<std::size_t>(1, s.size());
  if (H5Tset_size(type.get(), size) < 0 || H5Tset_strpad(type.get(), H5T_STR_NULLPAD) < 0)
    fail(path, "string type for '" + name + "'");
  H5Id space(H5Screate(H5S_SCALAR), H5Sclose);
  H5Id ds(H5Dcreate2(file, name.c_str(), type.get(), space.get(), lcpl, H5P_DEFAULT, H5P_DEFAULT), H5Dclose);
  if (!ds.valid()) fail(path, "create dataset '" + name + "'");
  const std::string padded = s.empty() ? std::string(1, '\0') : s;
  if (H5Dwrite(ds.get(), type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, padded.data()) < 0)
    fail(path, "write dataset '" + name + "'");
  const std::int64_t len = std::int64_t(s.size());
  writeInt64Attr(path, ds.get(), kLengthAttr, H5T_STD_I64LE, H5T_NATIVE_INT64, &len);
}

/// A dataset's extent and element size are read from the file, so one flipped bit can claim any size, and
/// the reader allocated what was claimed: past memory, std::bad_alloc escaped readCheckpoint, which is not
/// the IoError --resume falls back on; a claim of a few GiB was allocated and zero-filled before the read
/// failed. The claim is checked against the bytes that hold the data: never more than the file, and, unfiltered,
/// stored byte for byte (chunks may pad, so at least the claim); a filtered (deflate) dataset may expand
/// up to deflate's limit of about 1032:1.
void checkDatasetSize(const fs::path& path, hid_t ds, const std::string& name, hsize_t count,
                      std::size_t elementBytes, std::uintmax_t fileBytes) {
  constexpr std::uintmax_t kDeflateMaxRatio = 1032;
  const std::uintmax_t stored = H5Dget_storage_size(ds);
  H5Id dcpl(H5Dget_create_plist(ds), H5Pclose);
  if (!dcpl.valid()) fail(path, "creation properties of dataset '" + name + "'");
  const int filters = H5Pget_nfilters(dcpl.get());
  if (filters < 0) fail(path, "filters of dataset '" + name + "'");
  const bool tooMany = count > std::numeric_limits<std::uintmax_t>::max() / elementBytes;
  const std::uintmax_t claimed = tooMany ? 0 : std::uintmax_t(count) * elementBytes;
  if (tooMany || stored > fileBytes || claimed > (filters == 0 ? stored : stored * kDeflateMaxRatio))
    throw IoError(path, "dataset '" + name + "': claims " + (tooMany ? std::string("over 2^64") : std::to_string(claimed)) +
                            " bytes, " + std::to_string(stored) + " stored in a file of " + std::to_string(fileBytes) +
                            " (corrupt or truncated checkpoint)");
}

template <class T>
void readArray(const fs::path& path, hid_t ds, const std::string& name, std::vector<T>& out, std::uintmax_t fileBytes) {
  H5Id space(H5Dget_space(ds), H5Sclose);
  if (!space.valid()) fail(path, "dataspace of dataset '" + name + "'");
  if (H5Sget_simple_extent_ndims(space.get()) != 1)
    throw IoError(path, "dataset '" + name + "': expected a 1-D array");
  hsize_t n = 0;
  H5Sget_simple_extent_dims(space.get(), &n, nullptr);
  checkDatasetSize(path, ds, name, n, sizeof(T), fileBytes);
  out.resize(std::size_t(n));
  if (n > 0 && H5Dread(ds, H5Types<T>::mem(), H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
    fail(path, "read dataset '" + name + "'");
}

void readText(const fs::path& path, hid_t ds, hid_t fileType, const std::string& name, std::string& out,
              std::uintmax_t fileBytes) {
  const std::size_t size = H5Tget_size(fileType);
  if (H5Tis_variable_str(fileType) > 0 || size == 0)
    throw IoError(path, "dataset '" + name + "': expected a fixed-length string");
  {
    H5Id space(H5Dget_space(ds), H5Sclose);
    if (!space.valid()) fail(path, "dataspace of dataset '" + name + "'");
    const hssize_t points = H5Sget_simple_extent_npoints(space.get());
    if (points != 1) throw IoError(path, "dataset '" + name + "': expected one string, found " + std::to_string(points));
  }
  checkDatasetSize(path, ds, name, 1, size, fileBytes);
  std::string buf(size, '\0');
  H5Id mem(H5Tcopy(fileType), H5Tclose);
  if (H5Dread(ds, mem.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()) < 0)
    fail(path, "read dataset '" + name + "'");
  std::int64_t len = std::int64_t(size);
  if (H5Aexists(ds, kLengthAttr) > 0) {
    H5Id a(H5Aopen(ds, kLengthAttr, H5P_DEFAULT), H5Aclose);
    if (!a.valid() || H5Aread(a.get(), H5T_NATIVE_INT64, &len) < 0)
      fail(path, "dataset '" + name + "': attribute length");
  }
  if (len < 0 || std::size_t(len) > size) throw IoError(path, "dataset '" + name + "': bad length attribute");
  buf.resize(std::size_t(len));
  out = std::move(buf);
}

}  // namespace

void writeCheckpoint(const fs::path& path, const StateArchive& state, const CheckpointOptions& options) {
  validateNames(path, state);
  const std::uint64_t hash = state.hash();  // outside the lock: it is parallel and touches no HDF5
  std::lock_guard<std::mutex> lock(h5Mutex());
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // errors become IoError, not prints on stderr
  commitAtomic(path, [&](const fs::path& tmp) {
    // The 1.8 format at least (readable by HDF5 1.8 and h5py): checksummed metadata, see kMinSuperblockVersion.
    H5Id fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
    if (!fapl.valid() || H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_LATEST) < 0)
      fail(path, "file access properties");
    H5Id file(H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.get()), H5Fclose);
    if (!file.valid()) fail(path, "create " + tmp.string());
    H5Id lcpl(H5Pcreate(H5P_LINK_CREATE), H5Pclose);
    if (!lcpl.valid() || H5Pset_create_intermediate_group(lcpl.get(), 1) < 0) fail(path, "link properties");
    const std::int64_t version = kFormatVersion;
    writeInt64Attr(path, file.get(), kVersionAttr, H5T_STD_I64LE, H5T_NATIVE_INT64, &version);
    writeInt64Attr(path, file.get(), kHashAttr, H5T_STD_U64LE, H5T_NATIVE_UINT64, &hash);
    for (const auto& [name, v] : state.f32) writeArray(path, file.get(), lcpl.get(), name, v, options);
    for (const auto& [name, v] : state.f64) writeArray(path, file.get(), lcpl.get(), name, v, options);
    for (const auto& [name, v] : state.i64) writeArray(path, file.get(), lcpl.get(), name, v, options);
    for (const auto& [name, v] : state.u8) writeArray(path, file.get(), lcpl.get(), name, v, options);
    for (const auto& [name, s] : state.text) writeText(path, file.get(), lcpl.get(), name, s);
    if (!file.reset()) fail(path, "close " + tmp.string());
  });
}

StateArchive readCheckpoint(const fs::path& path) {
  StateArchive s;
  readCheckpoint(path, s);
  return s;
}

void readCheckpoint(const fs::path& path, StateArchive& s) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw IoError(path, "no such file");
  const std::uintmax_t fileBytes = fs::file_size(path, ec);
  if (ec) throw IoError(path, "size: " + ec.message());
  std::lock_guard<std::mutex> lock(h5Mutex());
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  if (H5Fis_hdf5(path.c_str()) <= 0) {
    H5Eclear2(H5E_DEFAULT);
    throw IoError(path, "not an HDF5 file (corrupt or truncated checkpoint)");
  }
  H5Id file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!file.valid()) fail(path, "open");
  // Only the superblock has been read so far: refuse a file without metadata checksums before any walk.
  H5F_info2_t info;
  if (H5Fget_info2(file.get(), &info) < 0) fail(path, "file information");
  if (info.super.version < kMinSuperblockVersion)
    throw IoError(path, "HDF5 superblock version " + std::to_string(info.super.version) +
                            " (no metadata checksums): not a checkpoint of this format (corrupt, or written by "
                            "another program or an older meltburn)");

  std::int64_t version = 0;
  std::uint64_t storedHash = 0;
  if (H5Aexists(file.get(), kVersionAttr) <= 0 || H5Aexists(file.get(), kHashAttr) <= 0)
    throw IoError(path, "not a meltburn checkpoint (no meltburn_checkpoint/state_hash attributes)");
  {
    H5Id a(H5Aopen(file.get(), kVersionAttr, H5P_DEFAULT), H5Aclose);
    if (!a.valid() || H5Aread(a.get(), H5T_NATIVE_INT64, &version) < 0) fail(path, "read attribute version");
    H5Id h(H5Aopen(file.get(), kHashAttr, H5P_DEFAULT), H5Aclose);
    if (!h.valid() || H5Aread(h.get(), H5T_NATIVE_UINT64, &storedHash) < 0) fail(path, "read attribute state_hash");
  }
  if (version != kFormatVersion)
    throw IoError(path, "checkpoint format version " + std::to_string(version) + ", this build reads " +
                            std::to_string(kFormatVersion));

  // Every link below the root, recursively; groups are skipped below, datasets become entries.
  std::vector<std::string> names;
  const herr_t visited = H5Lvisit(
      file.get(), H5_INDEX_NAME, H5_ITER_INC,
      [](hid_t, const char* name, const H5L_info_t*, void* data) -> herr_t {
        static_cast<std::vector<std::string>*>(data)->push_back(name);
        return 0;
      },
      &names);
  if (visited < 0) fail(path, "list datasets");

  // Entries of `s` not read from the file (by kind and name) are dropped at the end.
  std::set<std::string> seenF32, seenF64, seenI64, seenU8, seenText;
  for (const std::string& name : names) {
    H5Id obj(H5Oopen(file.get(), name.c_str(), H5P_DEFAULT), H5Oclose);
    if (!obj.valid()) fail(path, "open object '" + name + "'");
    const H5I_type_t kind = H5Iget_type(obj.get());
    if (kind == H5I_GROUP) continue;
    if (kind != H5I_DATASET) throw IoError(path, "object '" + name + "' is neither a group nor a dataset");
    H5Id type(H5Dget_type(obj.get()), H5Tclose);
    if (!type.valid()) fail(path, "type of dataset '" + name + "'");
    const H5T_class_t cls = H5Tget_class(type.get());
    const std::size_t size = H5Tget_size(type.get());
    if (cls == H5T_FLOAT && size == 4) {
      readArray(path, obj.get(), name, s.f32[name], fileBytes);
      seenF32.insert(name);
    } else if (cls == H5T_FLOAT && size == 8) {
      readArray(path, obj.get(), name, s.f64[name], fileBytes);
      seenF64.insert(name);
    } else if (cls == H5T_INTEGER && size == 8 && H5Tget_sign(type.get()) == H5T_SGN_2) {
      readArray(path, obj.get(), name, s.i64[name], fileBytes);
      seenI64.insert(name);
    } else if (cls == H5T_INTEGER && size == 1 && H5Tget_sign(type.get()) == H5T_SGN_NONE) {
      readArray(path, obj.get(), name, s.u8[name], fileBytes);
      seenU8.insert(name);
    } else if (cls == H5T_STRING) {
      readText(path, obj.get(), type.get(), name, s.text[name], fileBytes);
      seenText.insert(name);
    } else {
      throw IoError(path, "dataset '" + name + "': element type is not f32, f64, i64, u8 or string");
    }
  }
  if (!file.reset()) fail(path, "close");
  const auto prune = [](auto& m, const std::set<std::string>& seen) {
    std::erase_if(m, [&](const auto& e) { return !seen.count(e.first); });
  };
  prune(s.f32, seenF32);
  prune(s.f64, seenF64);
  prune(s.i64, seenI64);
  prune(s.u8, seenU8);
  prune(s.text, seenText);
  const std::uint64_t h = s.hash();
  if (h != storedHash)
    throw IoError(path, "state hash mismatch (file says " + std::to_string(storedHash) + ", values give " +
                            std::to_string(h) + "): corrupt checkpoint");
}

}  // namespace mb
