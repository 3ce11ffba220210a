// The projection system's report of solves that stop at max_iterations (systems/projection.cpp, issue 17):
// counted per frame with the worst residual, the liquid's air-band solve included, or an error that stops
// the frame naming the system and the residual.
#include <gtest/gtest.h>

#include <string>

#include "engine/core/schedule.h"
#include "engine/core/simulation.h"
#include "engine/scene/scene_json.h"

namespace mb {
namespace {

SceneDef shipped(const char* name, int resolution) {
  SceneDef s = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/" + name + ".json");
  s.fluid.resolution = resolution;
  return s;
}

TEST(Projection, SolvesStoppedAtMaxIterationsAreCountedWithTheWorstResidual) {
  SceneDef s = shipped("smoke_plume", 16);
  {
    Simulation sim(s);
    const FrameReport rep = sim.stepFrame();
    EXPECT_EQ(rep.pressureUnconverged, 0) << "the shipped settings converge";
    EXPECT_TRUE(rep.worstUnconvergedSystem.empty());
  }
  s.fluid.pressureMaxIterations = 1;
  Simulation sim(s);
  for (int f = 1; f <= 2; ++f) {
    const FrameReport rep = sim.stepFrame();
    // One projection per substep (no liquid); the source's inflow gives every one a right-hand side.
    EXPECT_GE(rep.pressureUnconverged, 1) << "frame " << f;
    EXPECT_LE(rep.pressureUnconverged, rep.substeps) << "frame " << f;
    EXPECT_EQ(rep.worstUnconvergedSystem, "projection");
    EXPECT_GT(rep.worstUnconvergedResidual, s.fluid.pressureTolerance);
    EXPECT_EQ(rep.pressureIterations, 1);
  }
}

TEST(Projection, TheLiquidsAirBandSolveIsCountedToo) {
  SceneDef s = shipped("dam_break", 32);
  s.liquid->particlesPerCell = 4;
  s.fluid.pressureMaxIterations = 1;
  Simulation sim(s);
  const FrameReport rep = sim.stepFrame();
  // The liquid's own solve and the air band's each stopped after one iteration in every substep. (At 16
  // cells the band's box is small enough for MGPCG's exact coarsest solve alone, which converges at once.)
  EXPECT_GT(rep.pressureUnconverged, rep.substeps);
  EXPECT_LE(rep.pressureUnconverged, 2 * rep.substeps);
}

TEST(Projection, UnconvergedAsAnErrorStopsTheFrameNamingTheSystemAndTheResidual) {
  SceneDef s = shipped("smoke_plume", 16);
  s.fluid.pressureMaxIterations = 1;
  s.fluid.pressureUnconverged = UnconvergedPolicy::Error;
  Simulation sim(s);
  try {
    sim.stepFrame();
    ADD_FAILURE() << "no SystemError";
  } catch (const SystemError& e) {
    EXPECT_EQ(e.system, "projection");
    EXPECT_EQ(e.frame, 1);
    const std::string what = e.what();
    EXPECT_NE(what.find("stopped at max_iterations 1 with relative residual"), std::string::npos) << what;
    EXPECT_NE(what.find("above the tolerance 1e-06"), std::string::npos) << what;
  }
}

}  // namespace
}  // namespace mb
