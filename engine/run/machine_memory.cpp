#include "engine/run/machine_memory.h"

#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <fstream>
#include <sstream>

namespace mb {

namespace {

std::string slurp(const char* path) {
  std::ifstream in(path);
  if (!in) return {};
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The number at the start of `s` (after spaces), or false.
bool leadingNumber(std::string_view s, unsigned long long& out) {
  std::size_t i = 0;
  while (i < s.size() && (s[i] == ' ' || s[i] == '\t')) ++i;
  const char* b = s.data() + i;
  const char* e = s.data() + s.size();
  const auto r = std::from_chars(b, e, out);
  return r.ec == std::errc() && r.ptr != b;
}

// "Key:   12345 kB" lines of /proc/meminfo: the value of `key` in bytes, or 0.
std::size_t meminfoValue(std::string_view text, std::string_view key) {
  std::size_t at = 0;
  while (at < text.size()) {
    const std::size_t end = std::min(text.find('\n', at), text.size());
    const std::string_view line = text.substr(at, end - at);
    at = end + 1;
    if (line.size() <= key.size() || line.substr(0, key.size()) != key || line[key.size()] != ':') continue;
    unsigned long long kib = 0;
    if (!leadingNumber(line.substr(key.size() + 1), kib)) return 0;
    return std::size_t(kib) * 1024;  // the kernel writes "kB" and means KiB
  }
  return 0;
}

}  // namespace

MachineMemory parseMeminfo(std::string_view meminfo) {
  if (const std::size_t b = meminfoValue(meminfo, "MemAvailable")) return {b, "MemAvailable in /proc/meminfo"};
  if (const std::size_t b = meminfoValue(meminfo, "MemTotal")) return {b, "MemTotal in /proc/meminfo"};
  return {};
}

MachineMemory cgroupLimit(std::string_view limitText) {
  unsigned long long limit = 0;
  if (!leadingNumber(limitText, limit)) return {};  // v2 writes "max" for no limit
  // v1 writes its "no limit" as LONG_MAX rounded down to a page: anything past 2^60 bytes is no limit.
  if (limit == 0 || limit >= (1ull << 60)) return {};
  return {std::size_t(limit), "the cgroup's memory limit"};
}

MachineMemory machineMemory() {
  MachineMemory m = parseMeminfo(slurp("/proc/meminfo"));
  if (m.bytes == 0) {
    const long pages = ::sysconf(_SC_PHYS_PAGES), page = ::sysconf(_SC_PAGESIZE);
    if (pages > 0 && page > 0) m = {std::size_t(pages) * std::size_t(page), "physical memory (sysconf)"};
  }
  // Inside a container the process's own group is mounted at the root of /sys/fs/cgroup (v2) or of
  // /sys/fs/cgroup/memory (v1); outside one the root group has no limit and this finds nothing.
  for (const char* path : {"/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"}) {
    const MachineMemory cg = cgroupLimit(slurp(path));
    if (cg.bytes > 0 && (m.bytes == 0 || cg.bytes < m.bytes)) m = cg;
  }
  return m;
}

}  // namespace mb
