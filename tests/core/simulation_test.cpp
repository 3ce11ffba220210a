// The stepper and the engine's contracts: substeps land on frame boundaries, the state hash is the same
// at 1 and 2 threads, a saved state resumes to the same hash, non-finite values are caught and named,
// a host can cancel and can hand in its own arena.
#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "components/liquid.h"
#include "components/mac_velocity.h"
#include "components/temperature.h"
#include "engine/core/simulation.h"
#include "engine/scene/scene_json.h"

namespace mb {
namespace {

SceneDef smallPlume(int resolution = 16) {
  SceneDef s = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/smoke_plume.json");
  s.fluid.resolution = resolution;
  s.frames = 3;
  return s;
}

double maxFaceSpeed(Simulation& sim) {
  const MacVelocity& vel = sim.world().require<MacVelocity>(sim.fluid());
  double m = 0;
  for (const Array3f* a : {&vel.u, &vel.v, &vel.w})
    for (float x : a->data) m = std::max(m, double(std::abs(x)));
  return m;
}

// The stepper's CFL limit (dt <= cfl dx / max|u|, with max|u| taken at the start of the substep) must be
// the bound that holds the step: max_dt is lifted to a whole frame, the vent blows at only 0.1 m/s and the
// buoyancy is ten times the scene's, so the CFL number (0.25 here) and the speed of the plume's rising gas
// alone limit the substeps. Every substep is checked against the speed the flow had when it began (the
// speed after the previous substep).
TEST(Stepper, SubstepsLandExactlyOnFrameBoundariesAndRespectCfl) {
  SceneDef s = smallPlume();
  s.cfl = 0.25;
  s.maxDt = 1.0 / s.fps;
  s.sources.at(0).velocity = Vec3d(0, 0.1, 0);
  s.fluid.buoyancyTemperature *= 10;
  Simulation sim(s);
  const double dx = s.fluid.shape().dx;
  double last = 0, startSpeed = maxFaceSpeed(sim), worst = 0, fastest = 0;
  int substeps = 0, belowMaxDt = 0;
  sim.onSubstep([&](const SubstepInfo& info) {
    EXPECT_GT(info.dt, 0);
    EXPECT_LE(info.dt, s.maxDt * (1 + 1e-12));
    EXPECT_NEAR(info.time, last + info.dt, 1e-12);
    // The Courant number of this substep with the flow's own speed (the vent's speed may bound it further).
    const double courant = info.dt * startSpeed / dx;
    EXPECT_LE(courant, s.cfl * (1 + 1e-9)) << "frame " << info.frame << " substep " << info.substep;
    worst = std::max(worst, courant);
    fastest = std::max(fastest, startSpeed);
    belowMaxDt += info.dt < 0.99 * s.maxDt;
    ++substeps;
    last = info.time;
    startSpeed = maxFaceSpeed(sim);
    return true;
  });
  const int frames = 12;
  for (int f = 1; f <= frames; ++f) {
    const FrameReport r = sim.stepFrame();
    EXPECT_EQ(r.time, f / s.fps) << "frame " << f;  // exactly, not approximately
    EXPECT_GE(r.substeps, 1);
  }
  std::printf("[stepper] %d substeps over %d frames (dx %.4f m), largest flow speed %.3f m/s, largest Courant number "
              "%.3f (cfl %.2f)\n", substeps, frames, dx, fastest, worst, s.cfl);
  // The limit binds: the steps are cut below max_dt, and the flow (not only the vent) runs near the bound.
  EXPECT_GT(belowMaxDt, substeps / 2);
  EXPECT_GT(worst, 0.9 * s.cfl);
}

TEST(Determinism, SameStateHashAtOneAndTwoThreads) {
  SceneDef s = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/fire_burner.json");
  s.fluid.resolution = 16;
  std::vector<std::uint64_t> h[2];
  for (int t : {1, 2}) {
    SimulationOptions o;
    o.threads = t;
    Simulation sim(s, o);
    EXPECT_EQ(sim.threads(), t);
    for (int f = 0; f < 4; ++f) h[t - 1].push_back(sim.stepFrame().stateHash);
  }
  EXPECT_EQ(h[0], h[1]);
  EXPECT_NE(h[0][0], h[0][1]);  // the state does change from frame to frame
}

TEST(Determinism, ResumedStateReachesTheSameHash) {
  const SceneDef s = smallPlume();
  Simulation a(s);
  a.stepFrame();
  const StateArchive mid = a.saveState();
  const std::uint64_t midHash = a.stateHash();
  a.stepFrame();
  const std::uint64_t expected = a.stepFrame().stateHash;
  Simulation b(s);
  EXPECT_NE(b.stateHash(), midHash);
  b.loadState(mid);
  EXPECT_EQ(b.frame(), 1);
  EXPECT_EQ(b.stateHash(), midHash) << "right after the load";
  b.stepFrame();
  EXPECT_EQ(b.stepFrame().stateHash, expected);
}

TEST(Reliability, NonFiniteValueStopsWithSystemFrameAndCell) {
  SceneDef s = smallPlume();
  Simulation sim(s);
  sim.stepFrame();
  // Corrupt one temperature cell: the first system that reads it spreads the NaN; the check after the
  // system that wrote it names the field and the cell.
  auto& T = sim.world().require<Temperature>(sim.fluid()).value;
  T(3, 4, 5) = std::nanf("");
  try {
    sim.stepFrame();
    FAIL() << "expected a SystemError";
  } catch (const SystemError& e) {
    EXPECT_EQ(e.frame, 2);
    const std::string msg = e.what();
    EXPECT_NE(msg.find("Temperature"), std::string::npos) << msg;
    EXPECT_NE(msg.find("cell ("), std::string::npos) << msg;
    std::printf("%s\n", msg.c_str());
  }
}

TEST(Host, CanCancelFromACallbackAndUseItsOwnArena) {
  tbb::task_arena arena(1);
  SimulationOptions o;
  o.arena = &arena;
  Simulation sim(smallPlume(), o);
  EXPECT_EQ(sim.threads(), 1);
  int calls = 0;
  sim.onSubstep([&](const SubstepInfo&) { return ++calls < 1; });
  EXPECT_THROW(sim.stepFrame(), Cancelled);
  EXPECT_EQ(calls, 1);
}

// Found by the ASan+UBSan pass (Melting.NodeIdsPersistAcrossRemeshes): a melting solid's liquid starts dry,
// its particle signs (int8, stored as bytes) are empty, and the snapshot memcpy'd from their data(), which
// may be null: undefined even for 0 bytes. Saving and loading such a state must still be exact.
TEST(Determinism, ADryMeltIntoLiquidStateSavesAndLoadsExactly) {
  const SceneDef s = parseScene(R"({"name": "dry_melt", "fluid": {"size": [1, 1, 1], "resolution": 8},
    "solids": [{"name": "cube", "shape": {"type": "box", "center": [0.5, 0.3, 0.5], "size": [0.3, 0.3, 0.3]},
                "lattice_spacing": 0.15, "refinement_levels": 0, "melt_rate": 0.05}]})");
  Simulation a(s);
  const StateArchive dry = a.saveState();
  bool emptyBytes = false;
  for (const auto& [name, v] : dry.u8) emptyBytes = emptyBytes || v.empty();
  EXPECT_TRUE(emptyBytes) << "the dry liquid should hold empty particle arrays";
  Simulation b(s);
  b.loadState(dry);
  EXPECT_EQ(b.stateHash(), a.stateHash());
  EXPECT_EQ(describeDifference(b.saveState(), dry), "");
}

// Particle positions are one array of 3-vectors (an (N, 3) view for hosts); the state keeps them as 3N
// floats, x0 y0 z0 x1 ..., and a stored array that is not whole 3-vectors is refused, naming it.
TEST(Determinism, ParticlePositionsAreStoredAsThreeFloatsEachAndAPartOfOneIsRefused) {
  SceneDef s = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/dam_break.json");
  s.fluid.resolution = 16;
  Simulation a(s);
  a.stepFrame();
  const ParticleSet& ps = a.world().require<LiquidParticles>(a.fluid()).set;
  ASSERT_GT(ps.size(), 1000u);
  StateArchive st = a.saveState();
  const std::string key = "fluid/LiquidParticles/position";
  ASSERT_EQ(st.f32.count(key), 1u);
  std::vector<float>& stored = st.f32[key];
  ASSERT_EQ(stored.size(), 3 * ps.size());
  const std::size_t last = ps.size() - 1;
  EXPECT_EQ(stored[3 * last + 1], ps.position[last].y());
  Simulation b(s);
  b.loadState(st);
  EXPECT_EQ(b.stateHash(), a.stateHash());
  stored.push_back(0.5f);
  try {
    b.loadState(st);
    FAIL() << "a position array of 3N + 1 floats was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("'" + key + "'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("3-vectors"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace mb
