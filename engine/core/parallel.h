#pragma once
/// \file
/// Parallel loops and deterministic reductions. Blocks have a fixed size that does not depend on the
/// thread count, and partial results are combined in block order, so a sum is bit-identical at any
/// number of threads (DESIGN.md part 3, determinism).
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <utility>
#include <vector>

// ThreadSanitizer builds (scripts/sanitize.sh tsan) define MB_TSAN.
#if defined(__SANITIZE_THREAD__)
#define MB_TSAN 1
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define MB_TSAN 1
#endif
#endif
#ifdef MB_TSAN
#include <tbb/task_arena.h>
extern "C" void __tsan_acquire(void* addr);
extern "C" void __tsan_release(void* addr);
#endif

namespace mb {

/// A happens-before edge told to ThreadSanitizer: what a thread did before tsanRelease(p) happens before
/// what another does after a later tsanAcquire(p) on the same address. No-ops outside TSan builds.
/// Needed because Debian's libtbb is not built with TSan: the synchronization by which TBB hands a task
/// to a worker and reports it done is invisible to TSan, so without these every parallel loop and every
/// step graph would look like races between the code before it, its tasks and the code after it.
inline void tsanRelease(const void* p) {
#ifdef MB_TSAN
  __tsan_release(const_cast<void*>(p));
#else
  (void)p;
#endif
}
inline void tsanAcquire(const void* p) {
#ifdef MB_TSAN
  __tsan_acquire(const_cast<void*>(p));
#else
  (void)p;
#endif
}

/// The orders TBB guarantees for one fork-join parallel loop, told to ThreadSanitizer (see tsanRelease):
/// everything before the loop happens before each block (construct the object before the loop, call
/// enter() first in each block), and each block before everything after the loop (leave() last in each
/// block, joined() after the loop). Blocks of one loop are not ordered among themselves, so a race
/// between two of them is still reported. No-ops outside TSan builds.
class ForkJoinSync {
 public:
  ForkJoinSync() { tsanRelease(&fork_); }
  void enter() const { tsanAcquire(&fork_); }
  void leave() const { tsanRelease(&join_); }
  void joined() const { tsanAcquire(&join_); }

 private:
  char fork_ = 0, join_ = 0;
};

/// Returns f(). In ThreadSanitizer builds f runs in an arena of one thread, so that every TBB loop inside
/// it runs on the calling thread. For OpenVDB's algorithms (mesh to level set, flood fill, dilation, a
/// tree's parallel destruction): their loops run in OpenVDB's headers and in libopenvdb and libtbb, none
/// instrumented or annotated, so TSan could only report their task hand-offs as races; serial, it still
/// checks the calling thread's accesses against the other threads'. A no-op wrapper otherwise.
template <class F>
decltype(auto) serialUnderTsan(F&& f) {
#ifdef MB_TSAN
  tbb::task_arena one(1);
  return one.execute(std::forward<F>(f));
#else
  return std::forward<F>(f)();
#endif
}

/// Runs body(begin, end) over [0, n) in blocks of `grain`, in parallel. grain = 0 runs serially
/// (the same code, handy for debugging).
template <class Body>
void parallelBlocks(std::size_t n, std::size_t grain, const Body& body) {
  if (n == 0) return;
  if (grain == 0) { body(std::size_t(0), n); return; }
  const ForkJoinSync sync;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, grain),
                    [&](const tbb::blocked_range<std::size_t>& r) {
                      sync.enter();
                      body(r.begin(), r.end());
                      sync.leave();
                    },
                    tbb::simple_partitioner());
  sync.joined();
}

/// tbb::parallel_for(0, n, fn): fn(i) for every index in [0, n), in parallel, told to ThreadSanitizer as
/// in parallelBlocks. It uses the blocked_range form with the same (auto) partitioner, because there TBB
/// copies this closure into its tasks; in the index form every worker reads the caller's closure, on the
/// caller's stack, before it can acquire anything, which TSan reports.
template <class Fn>
void parallelFor(std::size_t n, const Fn& fn) {
  if (n == 0) return;
  const ForkJoinSync sync;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n), [&](const tbb::blocked_range<std::size_t>& r) {
    sync.enter();
    for (std::size_t i = r.begin(); i != r.end(); ++i) fn(i);
    sync.leave();
  });
  sync.joined();
}

/// Runs item(i, list) for every i in [0, n) in parallel, each item appending to its own list, then joins
/// the lists in item order into `out`: what a serial loop over the items would collect, element for element,
/// at any thread count. `parts` keeps the lists between calls (their allocations are reused).
template <class T, class Item>
void collectInOrder(std::size_t n, std::vector<std::vector<T>>& parts, std::vector<T>& out, const Item& item) {
  parts.resize(n);
  parallelBlocks(n, 1, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {
      parts[i].clear();
      item(i, parts[i]);
    }
  });
  std::size_t total = 0;
  for (std::size_t i = 0; i < n; ++i) total += parts[i].size();
  out.clear();
  out.reserve(total);
  for (std::size_t i = 0; i < n; ++i) out.insert(out.end(), parts[i].begin(), parts[i].end());
}

/// Deterministic reduction: blockFn(begin, end) -> T over fixed blocks of `block` items, combined
/// left to right with combine(T, T). The result does not depend on the thread count.
template <class T, class BlockFn, class Combine>
T deterministicReduce(std::size_t n, std::size_t block, T identity, const BlockFn& blockFn,
                      const Combine& combine) {
  if (n == 0) return identity;
  block = std::max<std::size_t>(block, 1);
  const std::size_t nb = (n + block - 1) / block;
  std::vector<T> partial(nb, identity);
  parallelFor(nb, [&](std::size_t b) {
    const std::size_t lo = b * block, hi = std::min(n, lo + block);
    partial[b] = blockFn(lo, hi);
  });
  T acc = identity;
  for (const T& p : partial) acc = combine(acc, p);
  return acc;
}

/// Deterministic sum of blockFn(begin, end) -> double.
template <class BlockFn>
double deterministicSum(std::size_t n, std::size_t block, const BlockFn& blockFn) {
  return deterministicReduce<double>(n, block, 0.0, blockFn, [](double a, double b) { return a + b; });
}

/// Largest |value| of a float array (max is order independent; the fixed blocks keep it cheap to reason about).
inline double maxAbs(const std::vector<float>& a) {
  return deterministicReduce<double>(
      a.size(), std::size_t(1) << 15, 0.0,
      [&](std::size_t lo, std::size_t hi) {
        float m = 0;
        for (std::size_t i = lo; i < hi; ++i) m = std::max(m, std::abs(a[i]));
        return double(m);
      },
      [](double x, double y) { return std::max(x, y); });
}

}  // namespace mb
