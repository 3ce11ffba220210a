// The machine's memory as a bake sees it (engine/run/machine_memory.h): MemAvailable first, MemTotal on
// kernels without it, a cgroup's limit when smaller.
#include "engine/run/machine_memory.h"

#include <gtest/gtest.h>

#include <fstream>
#include <string>

namespace {

constexpr const char* kMeminfo =
    "MemTotal:       24683492 kB\n"
    "MemFree:        23750452 kB\n"
    "MemAvailable:   23945124 kB\n"
    "Buffers:          123456 kB\n";

TEST(MachineMemory, MemAvailableIsPreferredAndKiBAreBytesTimes1024) {
  const mb::MachineMemory m = mb::parseMeminfo(kMeminfo);
  EXPECT_EQ(m.bytes, std::size_t(23945124) * 1024);
  EXPECT_EQ(m.source, "MemAvailable in /proc/meminfo");
}

TEST(MachineMemory, MemTotalWhenTheKernelHasNoMemAvailable) {
  const mb::MachineMemory m = mb::parseMeminfo("MemTotal:        1000 kB\nMemFree:          900 kB\n");
  EXPECT_EQ(m.bytes, std::size_t(1000) * 1024);
  EXPECT_EQ(m.source, "MemTotal in /proc/meminfo");
  // A key that only starts like one is not it; nothing readable gives 0 (the check is then skipped).
  EXPECT_EQ(mb::parseMeminfo("MemAvailableX: 5 kB\nMemTotals: 7 kB\n").bytes, 0u);
  EXPECT_EQ(mb::parseMeminfo("").bytes, 0u);
  EXPECT_EQ(mb::parseMeminfo("MemAvailable: lots\n").bytes, 0u);
}

TEST(MachineMemory, CgroupLimitsAndTheirNoLimitSpellings) {
  EXPECT_EQ(mb::cgroupLimit("8589934592\n").bytes, std::size_t(8) << 30);
  EXPECT_EQ(mb::cgroupLimit("max\n").bytes, 0u);                   // v2: no limit
  EXPECT_EQ(mb::cgroupLimit("9223372036854771712\n").bytes, 0u);   // v1: no limit (LONG_MAX, page-rounded)
  EXPECT_EQ(mb::cgroupLimit("").bytes, 0u);                        // no such file
}

TEST(MachineMemory, ThisMachineReportsNoMoreThanItsMemTotal) {
  const mb::MachineMemory m = mb::machineMemory();
  ASSERT_GT(m.bytes, 0u) << "Linux has /proc/meminfo or sysconf";
  EXPECT_FALSE(m.source.empty());
  std::ifstream in("/proc/meminfo");
  std::string total;  // the MemTotal line alone, which parseMeminfo then has to fall back to
  for (std::string line; std::getline(in, line);)
    if (line.rfind("MemTotal:", 0) == 0) total = line + "\n";
  if (!total.empty()) EXPECT_LE(m.bytes, mb::parseMeminfo(total).bytes);
}

}  // namespace
