#include "engine/io/state_archive.h"

#include <tbb/parallel_for.h>

#include <cstring>
#include <sstream>

#include "engine/core/parallel.h"

namespace mb {
namespace {

// Odd 64-bit constants with well-spread bits (the golden ratio and primes used by common
// multiply-rotate hashes); any odd constant makes the multiplications bijective.
constexpr std::uint64_t kK1 = 0x9E3779B185EBCA87ull;
constexpr std::uint64_t kK2 = 0xC2B2AE3D27D4EB4Full;
constexpr std::uint64_t kK3 = 0x165667B19E3779F9ull;
constexpr std::uint64_t kK4 = 0x85EBCA77C2B2AE63ull;

/// Entries bigger than this are hashed as independent chunks in parallel (fixed size, so the result
/// does not depend on the thread count).
constexpr std::size_t kChunkBytes = std::size_t(1) << 20;

inline std::uint64_t rotl(std::uint64_t x, int r) { return (x << r) | (x >> (64 - r)); }

inline std::uint64_t load64(const unsigned char* p) {
  std::uint64_t w;
  std::memcpy(&w, p, 8);  // little-endian on x86-64 (documented in the header)
  return w;
}

/// One lane step. For a fixed word each step is a bijection of acc (xor, rotation and multiplication
/// by an odd constant all are), so changing any single word always changes the lane's final value.
inline std::uint64_t round(std::uint64_t acc, std::uint64_t w) { return rotl(acc ^ (w * kK1), 29) * kK2; }

/// murmur3's 64-bit finalizer: every input bit affects every output bit with probability ~1/2.
inline std::uint64_t fmix64(std::uint64_t h) {
  h ^= h >> 33;
  h *= 0xFF51AFD7ED558CCDull;
  h ^= h >> 29;
  h *= 0xC4CEB9FE1A85EC53ull;
  h ^= h >> 32;
  return h;
}

/// hashBytes for large buffers: fixed chunks hashed in parallel, chunk hashes hashed in order.
std::uint64_t hashChunked(const void* data, std::size_t bytes, std::uint64_t seed) {
  if (bytes <= kChunkBytes) return hashBytes(data, bytes, seed);
  const auto* p = static_cast<const unsigned char*>(data);
  const std::size_t n = (bytes + kChunkBytes - 1) / kChunkBytes;
  std::vector<std::uint64_t> part(n);
  parallelFor(n, [&](std::size_t c) {
    const std::size_t lo = c * kChunkBytes, len = std::min(kChunkBytes, bytes - lo);
    part[c] = hashBytes(p + lo, len, seed + c);
  });
  return hashBytes(part.data(), n * sizeof(std::uint64_t), seed ^ bytes);
}

/// Folds one entry (map tag, name, element count, values) into the running archive hash.
std::uint64_t foldEntry(std::uint64_t state, std::uint64_t tag, const std::string& name, std::size_t count,
                        const void* data, std::size_t bytes) {
  const std::uint64_t rec[5] = {tag, name.size(), hashBytes(name.data(), name.size(), tag), count,
                                hashChunked(data, bytes, tag)};
  return hashBytes(rec, sizeof rec, state);
}

template <class Map>
std::uint64_t foldMap(std::uint64_t state, std::uint64_t tag, const Map& m) {
  state = hashBytes(&tag, 8, state ^ m.size());  // the tag and entry count even when the map is empty
  for (const auto& [name, v] : m) {
    using T = typename std::decay_t<decltype(v)>::value_type;
    state = foldEntry(state, tag, name, v.size(), v.data(), v.size() * sizeof(T));
  }
  return state;
}

template <class Map>
std::size_t bytesOf(const Map& m) {
  std::size_t b = 0;
  for (const auto& [name, v] : m) b += v.size() * sizeof(typename std::decay_t<decltype(v)>::value_type);
  return b;
}

template <class T>
std::string valueText(const T& x) {
  std::ostringstream s;
  s.precision(17);
  if constexpr (sizeof(T) == 1) s << int(x); else s << x;
  return s.str();
}

template <class Map>
std::string diffMap(const char* kind, const Map& a, const Map& b) {
  for (const auto& [name, va] : a) {
    auto it = b.find(name);
    if (it == b.end()) return std::string(kind) + " '" + name + "': only in the first archive";
    const auto& vb = it->second;
    if (va.size() != vb.size())
      return std::string(kind) + " '" + name + "': " + std::to_string(va.size()) + " vs " +
             std::to_string(vb.size()) + " elements";
    using T = typename std::decay_t<decltype(va)>::value_type;
    for (std::size_t i = 0; i < va.size(); ++i) {
      if (std::memcmp(&va[i], &vb[i], sizeof(T)) != 0)
        return std::string(kind) + " '" + name + "': element " + std::to_string(i) + " differs (" +
               valueText(va[i]) + " vs " + valueText(vb[i]) + ")";
    }
  }
  for (const auto& [name, vb] : b)
    if (!a.count(name)) return std::string(kind) + " '" + name + "': only in the second archive";
  return {};
}

}  // namespace

std::uint64_t hashBytes(const void* data, std::size_t bytes, std::uint64_t seed) {
  const auto* p = static_cast<const unsigned char*>(data);
  std::uint64_t a0 = seed + kK1 + kK2, a1 = seed + kK2, a2 = seed ^ kK3, a3 = seed - kK1;
  std::size_t n = bytes;
  for (; n >= 32; n -= 32, p += 32) {
    a0 = round(a0, load64(p));
    a1 = round(a1, load64(p + 8));
    a2 = round(a2, load64(p + 16));
    a3 = round(a3, load64(p + 24));
  }
  // Tail: whole words, then one zero-padded partial word, into lanes 0..3 in turn. The byte count in
  // the final mix keeps "abc" and "abc\0" apart.
  std::uint64_t* lanes[4] = {&a0, &a1, &a2, &a3};
  int l = 0;
  for (; n >= 8; n -= 8, p += 8) { *lanes[l] = round(*lanes[l], load64(p)); ++l; }
  if (n > 0) {
    std::uint64_t w = 0;
    std::memcpy(&w, p, n);
    *lanes[l] = round(*lanes[l], w);
  }
  std::uint64_t h = rotl(a0, 1) + rotl(a1, 7) + rotl(a2, 12) + rotl(a3, 18);
  h ^= std::uint64_t(bytes) * kK4;
  return fmix64(h ^ (h >> 31) * kK3);
}

std::uint64_t StateArchive::hash() const {
  std::uint64_t h = 0x6D656C746275726Eull;  // "meltburn"
  h = foldMap(h, 1, f32);
  h = foldMap(h, 2, f64);
  h = foldMap(h, 3, i64);
  h = foldMap(h, 4, u8);
  h = foldMap(h, 5, text);  // std::string is a vector of chars here
  return h;
}

std::size_t StateArchive::byteSize() const {
  std::size_t b = bytesOf(f32) + bytesOf(f64) + bytesOf(i64) + bytesOf(u8);
  for (const auto& [name, s] : text) b += s.size();
  return b;
}

std::size_t StateArchive::entryCount() const {
  return f32.size() + f64.size() + i64.size() + u8.size() + text.size();
}

std::string describeDifference(const StateArchive& a, const StateArchive& b) {
  std::string d = diffMap("f32", a.f32, b.f32);
  if (d.empty()) d = diffMap("f64", a.f64, b.f64);
  if (d.empty()) d = diffMap("i64", a.i64, b.i64);
  if (d.empty()) d = diffMap("u8", a.u8, b.u8);
  if (d.empty()) {
    for (const auto& [name, sa] : a.text) {
      auto it = b.text.find(name);
      if (it == b.text.end()) return "text '" + name + "': only in the first archive";
      if (sa != it->second) return "text '" + name + "': contents differ";
    }
    for (const auto& [name, sb] : b.text)
      if (!a.text.count(name)) return "text '" + name + "': only in the second archive";
  }
  return d;
}

}  // namespace mb
