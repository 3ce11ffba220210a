#pragma once
/// \file
/// How much memory this machine can give a bake that starts now, for refusing a scene whose estimated
/// peak (estimateMemory) would not fit: better exit 2 at once than be killed by the OOM killer hours into
/// an unattended bake.
///
/// The figure is /proc/meminfo's MemAvailable: the kernel's estimate of what a new process can allocate
/// without swapping, free memory plus the page cache and slabs it can reclaim. MemTotal would ignore the
/// other jobs of a farm machine (a second bake holding 20 GB makes the machine's 24 GB of no use to this
/// one), MemFree would count the reclaimable cache as used. Kernels before 3.14 have no MemAvailable:
/// then MemTotal, then sysconf's physical pages. Inside a cgroup memory limit (containers, systemd
/// slices) the kernel kills at that limit whatever /proc/meminfo shows, so the limit is taken when smaller
/// (cgroup v2 memory.max, or v1 memory.limit_in_bytes; the limit itself, not the room left under it, as
/// the group's usage counts page cache the kernel reclaims before it kills anything).
#include <cstddef>
#include <string>
#include <string_view>

namespace mb {

struct MachineMemory {
  std::size_t bytes = 0;  ///< 0 when nothing could be read
  std::string source;     ///< where `bytes` comes from, for messages: "MemAvailable in /proc/meminfo", ...
};

/// Reads this machine's (and this process's cgroup's) memory as described in the file comment.
MachineMemory machineMemory();

/// MemAvailable (else MemTotal) from the text of /proc/meminfo; bytes = 0 when neither is there.
MachineMemory parseMeminfo(std::string_view meminfo);

/// A cgroup's memory limit from the text of memory.max (v2) or memory.limit_in_bytes (v1); bytes = 0 when
/// there is none: "max", v1's "unlimited" (a number near 2^63), or text that does not parse.
MachineMemory cgroupLimit(std::string_view limitText);

}  // namespace mb
