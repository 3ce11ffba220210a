#pragma once
// Test support: the determinism contract of DESIGN.md part 3 for one scene. The state hash after
// `scene.frames` frames is the same at 1 and 2 threads, a run saved after `saveAt` frames and
// loaded into a fresh simulation reaches it too, and a load after any other frame reaches the next
// frame's hash. Right after the load the fresh simulation must stand
// at frame `saveAt` with the saved state's hash: without that check a loadState that did nothing would
// replay the run from frame 0 and still reach the final hash.
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "engine/core/simulation.h"

namespace mb::test {

inline void expectSameHashAtOneAndTwoThreadsAndAfterAResume(const SceneDef& scene, int saveAt) {
  std::uint64_t hash[2];
  // The 2-thread run keeps each frame's state and hash: a load at any frame, stepped one frame, must
  // reach the next hash (a derived cache rebuilt one substep late after a load shows only at the frames
  // where it changes, as a burning cloth's mesh did), and the load at `saveAt` runs to the end.
  std::vector<StateArchive> saved;
  std::vector<std::uint64_t> frameHash;
  for (int t = 1; t <= 2; ++t) {
    SimulationOptions o;
    o.threads = t;
    Simulation sim(scene, o);
    FrameReport rep;
    while (sim.frame() < scene.frames) {
      if (t == 2) saved.push_back(sim.saveState());
      rep = sim.stepFrame();
      if (t == 2) frameHash.push_back(rep.stateHash);
    }
    hash[t - 1] = rep.stateHash;
  }
  EXPECT_EQ(hash[0], hash[1]) << "1 and 2 threads";
  ASSERT_GT(saveAt, 0);
  ASSERT_LT(saveAt, scene.frames);
  for (int f = 1; f < scene.frames; ++f) {
    Simulation b(scene);
    const std::uint64_t savedHash = frameHash[std::size_t(f) - 1];
    if (f == saveAt) ASSERT_NE(b.stateHash(), savedHash) << "a fresh simulation already has the saved state: the check below is empty";
    b.loadState(saved[std::size_t(f)]);
    ASSERT_EQ(b.frame(), f) << "the frame counter after the load";
    ASSERT_EQ(b.stateHash(), savedHash) << "the state right after the load at frame " << f;
    FrameReport rep;
    int steps = 0;
    const int until = f == saveAt ? scene.frames : f + 1;
    while (b.frame() < until) {
      rep = b.stepFrame();
      ++steps;
    }
    EXPECT_EQ(steps, until - f) << "frames stepped after the resume";
    EXPECT_EQ(rep.stateHash, frameHash[std::size_t(until) - 1]) << "resumed after frame " << f << ", at frame " << until;
  }
}

}  // namespace mb::test
