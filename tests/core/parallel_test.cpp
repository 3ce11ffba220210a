// engine/core/parallel.h: the parallel helpers whose results must not depend on the thread count.
#include "engine/core/parallel.h"

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <cstddef>
#include <vector>

namespace mb {
namespace {

// Item i appends (i * 7) % 5 entries, a pattern with empty items between full ones.
void itemEntries(std::size_t i, std::vector<std::size_t>& list) {
  for (std::size_t q = 0; q < (i * 7) % 5; ++q) list.push_back(1000 * i + q);
}

TEST(Parallel, CollectInOrderGivesTheSerialListAtOneAndTwoThreads) {
  const std::size_t n = 5000;
  std::vector<std::size_t> serial;
  for (std::size_t i = 0; i < n; ++i) itemEntries(i, serial);
  std::vector<std::vector<std::size_t>> parts;
  for (const int threads : {1, 2, 2}) {
    tbb::task_arena arena(threads);
    std::vector<std::size_t> out = {42};  // replaced, not appended to
    arena.execute([&] { collectInOrder(n, parts, out, itemEntries); });
    EXPECT_EQ(out, serial) << threads << " threads";
  }
  // Fewer items than before: the kept lists beyond n are not joined.
  std::vector<std::size_t> out, fewer;
  for (std::size_t i = 0; i < 10; ++i) itemEntries(i, fewer);
  collectInOrder(10, parts, out, itemEntries);
  EXPECT_EQ(out, fewer);
}

}  // namespace
}  // namespace mb
