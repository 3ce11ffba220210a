#pragma once
// Test support: the determinism contract of DESIGN.md part 3 for one scene. The state hash after
// `scene.frames` frames is the same at 1 and 2 threads, and a run saved after `saveAt` frames and
// loaded into a fresh simulation reaches it too. Right after the load the fresh simulation must stand
// at frame `saveAt` with the saved state's hash: without that check a loadState that did nothing would
// replay the run from frame 0 and still reach the final hash.
#include <gtest/gtest.h>

#include <cstdint>

#include "engine/core/simulation.h"

namespace mb::test {

inline void expectSameHashAtOneAndTwoThreadsAndAfterAResume(const SceneDef& scene, int saveAt) {
  std::uint64_t hash[2];
  for (int t = 1; t <= 2; ++t) {
    SimulationOptions o;
    o.threads = t;
    Simulation sim(scene, o);
    FrameReport rep;
    while (sim.frame() < scene.frames) rep = sim.stepFrame();
    hash[t - 1] = rep.stateHash;
  }
  EXPECT_EQ(hash[0], hash[1]) << "1 and 2 threads";
  Simulation a(scene);
  for (int f = 0; f < saveAt; ++f) a.stepFrame();
  const StateArchive saved = a.saveState();
  const std::uint64_t savedHash = a.stateHash();
  Simulation b(scene);
  ASSERT_NE(b.stateHash(), savedHash) << "a fresh simulation already has the saved state: the check below is empty";
  b.loadState(saved);
  ASSERT_EQ(b.frame(), saveAt) << "the frame counter after the load";
  ASSERT_EQ(b.stateHash(), savedHash) << "the state right after the load";
  FrameReport rep;
  int steps = 0;
  while (b.frame() < scene.frames) {
    rep = b.stepFrame();
    ++steps;
  }
  EXPECT_EQ(steps, scene.frames - saveAt) << "frames stepped after the resume";
  EXPECT_EQ(rep.stateHash, hash[0]) << "resumed after frame " << saveAt;
}

}  // namespace mb::test
