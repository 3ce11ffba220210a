#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <atomic>
#include <chrono>
#include <thread>

#include "engine/core/schedule.h"

namespace mb {
namespace {

struct A { static constexpr const char* kName = "A"; };
struct B { static constexpr const char* kName = "B"; };
struct C { static constexpr const char* kName = "C"; };
struct D { static constexpr const char* kName = "D"; };

SystemDesc sys(std::string name, Access acc, SystemFn fn = [](World&, const StepContext&) {}) {
  return SystemDesc{std::move(name), std::move(acc), std::move(fn)};
}

TEST(Schedule, ConflictsBecomeEdgesInRegistrationOrderAndAreReduced) {
  Schedule s;
  s.add(sys("writeA", Access().write<A>()));
  s.add(sys("readA_writeB", Access().read<A>().write<B>()));
  s.add(sys("readA_writeC", Access().read<A>().write<C>()));
  s.add(sys("readBC_writeA", Access().read<B>().read<C>().write<A>()));
  const auto& e = s.edges();
  const std::vector<std::pair<int, int>> expected = {{0, 1}, {0, 2}, {1, 3}, {2, 3}};
  EXPECT_EQ(e, expected);  // 0->3 (write/write on A) is implied through 1 and 2, so it is dropped
  const std::string dot = s.dot();
  EXPECT_NE(dot.find("s0 -> s1 [label=\"A\"]"), std::string::npos);
  EXPECT_NE(dot.find("s1 -> s3 [label=\"B,A\"]"), std::string::npos);
}

// Two systems meet here: each waits until the other has arrived, which can only finish if the graph runs
// them at the same time (after 5 s the wait gives up and overlapped is false).
struct Rendezvous {
  std::atomic<int> started{0};
  bool overlapped = true;
  void meet() {
    ++started;
    const auto t0 = std::chrono::steady_clock::now();
    while (started.load() < 2) {
      if (std::chrono::steady_clock::now() - t0 > std::chrono::seconds(5)) { overlapped = false; return; }
      std::this_thread::yield();
    }
  }
};

TEST(Schedule, IndependentSystemsRunConcurrently) {
  // Two readers of A with no conflict between them: each waits until the other has started, which
  // can only finish if the graph runs them at the same time.
  tbb::task_arena arena(2);
  Rendezvous meeting;
  auto body = [&](World&, const StepContext&) { meeting.meet(); };
  Schedule s;
  s.add(sys("r1", Access().read<A>().write<B>(), body));
  s.add(sys("r2", Access().read<A>().write<C>(), body));
  World w;
  StepContext ctx;
  arena.execute([&] { s.run(w, ctx); });
  EXPECT_TRUE(meeting.overlapped);
  EXPECT_TRUE(s.edges().empty());
}

TEST(Schedule, FailureNamesTheSystemAndFrameAndStopsDependents) {
  bool ranAfter = false;
  Schedule s;
  s.add(sys("ok", Access().write<A>()));
  s.add(sys("broken", Access().read<A>().write<B>(),
            [](World&, const StepContext&) { throw std::runtime_error("bad cell (1, 2, 3)"); }));
  s.add(sys("after", Access().read<B>(), [&](World&, const StepContext&) { ranAfter = true; }));
  World w;
  StepContext ctx;
  ctx.frame = 7;
  try {
    s.run(w, ctx);
    FAIL() << "expected a SystemError";
  } catch (const SystemError& e) {
    EXPECT_EQ(e.system, "broken");
    EXPECT_EQ(e.frame, 7);
    EXPECT_NE(std::string(e.what()).find("bad cell (1, 2, 3)"), std::string::npos);
  }
  EXPECT_FALSE(ranAfter);
}

// A system that fails while an independent one runs at the same time: only the failed system's dependents,
// direct or not, are skipped. Each node once read every node's error slot, a data race with the failing
// system's write that ThreadSanitizer reports here (the tsan pass of scripts/sanitize.sh), and a timing-
// dependent skip of independent systems that started after the failure.
TEST(Schedule, AFailureSkipsOnlyItsDependentsWhileOthersRunConcurrently) {
  tbb::task_arena arena(2);
  Rendezvous meeting;
  bool otherRan = false, afterOtherRan = false, afterBrokenRan = false, chainRan = false;
  auto meet = [&] { meeting.meet(); };
  Schedule s;
  s.add(sys("broken", Access().read<A>().write<B>(), [&](World&, const StepContext&) {
    meet();
    throw std::runtime_error("bad cell");
  }));
  s.add(sys("other", Access().read<A>().write<C>(), [&](World&, const StepContext&) {
    meet();
    otherRan = true;
  }));
  s.add(sys("afterBroken", Access().read<B>().write<D>(), [&](World&, const StepContext&) { afterBrokenRan = true; }));
  s.add(sys("afterAfterBroken", Access().read<D>(), [&](World&, const StepContext&) { chainRan = true; }));
  s.add(sys("afterOther", Access().read<C>(), [&](World&, const StepContext&) { afterOtherRan = true; }));
  World w;
  StepContext ctx;
  ctx.frame = 3;
  std::string failed;
  arena.execute([&] {
    try {
      s.run(w, ctx);
    } catch (const SystemError& e) {
      failed = e.system;
    }
  });
  EXPECT_TRUE(meeting.overlapped) << "the two systems did not run at the same time";
  EXPECT_EQ(failed, "broken");
  EXPECT_TRUE(otherRan);
  EXPECT_TRUE(afterOtherRan) << "a system with no path from the failed one is not skipped";
  EXPECT_FALSE(afterBrokenRan);
  EXPECT_FALSE(chainRan) << "a dependent of a skipped system is skipped too";
}

}  // namespace
}  // namespace mb
