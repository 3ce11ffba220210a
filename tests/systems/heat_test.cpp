// Solids warmed by the liquid around them (issue 12; paper section IX, the melting speed linear in the
// temperature): the nodes near the surface take the fluid's temperature one cell out, and the front
// moves at melt_coefficient (T - T_melt).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "components/solid_mesh.h"
#include "components/temperature.h"
#include "engine/core/simulation.h"
#include "tests/support/determinism.h"

namespace mb {
namespace {

// A kinematic block of ice in a still pool (no gravity, so the liquid stays put) at `water` K, under air
// at `air` K, its nodes exchanging heat quickly with the fluid around them.
SceneDef iceInWater(double water, double air, double blockCentreY, double waterLevel) {
  SceneDef s;
  s.name = "ice_in_water";
  s.fps = 24;
  s.fluid.size = Vec3d(0.4, 0.4, 0.4);
  s.fluid.resolution = 20;
  s.fluid.gravity = Vec3d::Zero();
  s.fluid.ambientTemperature = air;
  LiquidDef l;
  l.temperature = water;
  ShapeDef pool;
  pool.kind = ShapeKind::Box;
  pool.center = Vec3d(0.2, 0.5 * waterLevel, 0.2);
  pool.halfExtents = Vec3d(0.3, 0.5 * waterLevel, 0.3);
  l.shape = pool;
  s.liquid = l;
  SolidDef ice;
  ice.name = "ice";
  ice.shape.kind = ShapeKind::Box;
  ice.shape.center = Vec3d(0.2, blockCentreY, 0.2);
  ice.shape.halfExtents = Vec3d::Constant(0.06);
  ice.latticeSpacing = 0.04;
  ice.refinementLevels = 2;
  ice.temperature = 263.15;
  ice.meltTemperature = 273.15;
  ice.meltCoefficient = 2e-4;  // m/(s K): 4 mm/s at 20 K above melting
  ice.heatTransferRate = 40;   // 1/s: the surface nodes follow the water within a few substeps
  s.solids.push_back(ice);
  return s;
}

// The extent of a solid's embedded surface along `axis`.
double surfaceWidth(const SolidMesh& sm, int axis) {
  float lo = 1e9f, hi = -1e9f;
  for (const Vec3f& p : sm.surfaceWorld) {
    lo = std::min(lo, p[axis]);
    hi = std::max(hi, p[axis]);
  }
  return double(hi - lo);
}

// How far the faces of the block have receded after `frames` frames (mean over the three axes, from the
// embedded surface's extent), and the substep length the run used.
double recession(const SceneDef& s, int frames, double& dt) {
  Simulation sim(s);
  auto width = [&](int axis) { return surfaceWidth(sim.world().all<SolidMesh>().at(0), axis); };
  double w0[3];
  for (int a = 0; a < 3; ++a) w0[a] = width(a);
  int substeps = 0;
  for (int f = 0; f < frames; ++f) substeps += sim.stepFrame().substeps;
  dt = frames / s.fps / substeps;
  double r = 0;
  for (int a = 0; a < 3; ++a) r += (w0[a] - width(a)) / 2 / 3;
  return r;
}

// The front the paper's model gives for this block: each substep the surface nodes relax toward the water
// by backward Euler, T' = (T + k dt T_w) / (1 + k dt), then the front moves c max(0, T' - T_melt) dt.
double expectedRecession(const SolidDef& ice, double water, double dt, int substeps) {
  double T = ice.temperature, r = 0;
  for (int n = 0; n < substeps; ++n) {
    T = (T + ice.heatTransferRate * dt * water) / (1 + ice.heatTransferRate * dt);
    r += ice.meltCoefficient * std::max(0.0, T - ice.meltTemperature) * dt;
  }
  return r;
}

// In water at 60 C a block melts three times as fast as at 20 C: the front's speed is linear in
// T - T_melt (60 / 20) once the surface has taken the water's temperature. Each front follows the model
// (the nodes' warming and the linear speed) within 10%, and their ratio within 5%.
TEST(SolidHeat, ABlockInWaterAt60CMeltsThreeTimesAsFastAsAt20C) {
  const int frames = 6;  // 0.25 s
  double r[2], e[2];
  const double water[2] = {333.15, 293.15};
  for (int c = 0; c < 2; ++c) {
    SceneDef s = iceInWater(water[c], water[c], 0.2, 0.4);
    double dt = 0;
    r[c] = recession(s, frames, dt);
    e[c] = expectedRecession(s.solids[0], water[c], dt, int(std::lround(frames / s.fps / dt)));
    std::printf("[heat] water at %.0f C: faces receded %.4f m in 0.25 s, the model %.4f m\n", water[c] - 273.15, r[c], e[c]);
    EXPECT_NEAR(r[c] / e[c], 1.0, 0.1);
  }
  std::printf("[heat] ratio %.3f, the model's %.3f (linear speed alone: 3)\n", r[0] / r[1], e[0] / e[1]);
  EXPECT_NEAR((r[0] / r[1]) / (e[0] / e[1]), 1.0, 0.05);
}

// Half in 40 C water under -10 C air: the wet half melts, the dry half stays.
TEST(SolidHeat, ABlockHalfInHotWaterMeltsOnTheWetSideOnly) {
  SceneDef s = iceInWater(313.15, 263.15, 0.2, 0.2);  // water up to y = 0.2, the block's middle
  Simulation sim(s);
  auto extent = [&](float& lo, float& hi) {
    const SolidMesh& sm = sim.world().all<SolidMesh>().at(0);
    lo = 1e9f;
    hi = -1e9f;
    for (const Vec3f& p : sm.surfaceWorld) {
      lo = std::min(lo, p.y());
      hi = std::max(hi, p.y());
    }
  };
  float lo0, hi0;
  extent(lo0, hi0);
  int substeps = 0;
  for (int f = 0; f < 6; ++f) substeps += sim.stepFrame().substeps;
  const double model = expectedRecession(s.solids[0], 313.15, 6 / s.fps / substeps, substeps);
  float lo, hi;
  extent(lo, hi);
  const SolidMesh& sm = sim.world().all<SolidMesh>().at(0);
  double wetT = 0, dryT = 0;
  int wet = 0, dry = 0;
  for (std::size_t i = 0; i < sm.mesh.nodeCount(); ++i) {
    if (sm.mesh.nodePhi[i] < -0.02) continue;  // surface nodes
    if (sm.mesh.nodeMaterial[i].y() < 0.17f) { wetT += sm.temperature[i]; ++wet; }
    if (sm.mesh.nodeMaterial[i].y() > 0.23f) { dryT += sm.temperature[i]; ++dry; }
  }
  std::printf("[heat] bottom face %.4f -> %.4f m (the model: %.4f m up), top face %.4f -> %.4f m; surface nodes: "
              "wet %.1f K, dry %.1f K\n", lo0, lo, model, hi0, hi, wetT / wet, dryT / dry);
  EXPECT_NEAR((lo - lo0) / model, 1.0, 0.15) << "the wet bottom melted as the model says";
  EXPECT_NEAR(hi, hi0, 1e-5f) << "the dry top stayed";
  EXPECT_GT(wetT / wet, 300.0);
  EXPECT_LT(dryT / dry, 273.15);
}

// Latent heat (beyond the paper, off by default, SolidDef::latentHeat): a block melting in 40 C water takes
// L rho_s V from the water for the volume V it loses. The water's thermal energy, the sum of rho c T dx^3
// over the cells outside the block's starting box (the melt's own liquid appears inside it; the faces
// recede less than the half cell that would move the cells the heat comes from inside), falls by what the
// stats report taken, and that is L rho_s times the block's loss of embedded volume within 2% (the heat
// follows the level set's own measure of what melted at each point of the front); nothing was unmet.
TEST(SolidHeat, WithLatentHeatTheWaterGivesTheHeatTheMeltTakes) {
  const int frames = 6;  // 0.25 s
  double recessions[2];
  for (int latent = 0; latent < 2; ++latent) {
    SceneDef s = iceInWater(313.15, 313.15, 0.2, 0.4);
    SolidDef& ice = s.solids[0];
    ice.dynamics.density = 917;
    if (latent) ice.latentHeat = 3.34e5;  // J/kg, ice
    Simulation sim(s);
    const GridShape g = s.fluid.shape();
    auto waterEnergy = [&] {
      const Array3f& T = sim.world().all<Temperature>().at(0).value;
      double e = 0;
      for (int k = 0; k < g.nz; ++k)
        for (int j = 0; j < g.ny; ++j)
          for (int i = 0; i < g.nx; ++i) {
            const Vec3d c = g.cellCenter(i, j, k) - ice.shape.center;
            if (c.cwiseAbs().maxCoeff() < ice.shape.halfExtents.x()) continue;
            e += s.liquid->density * s.liquid->specificHeat * T(i, j, k) * g.dx * g.dx * g.dx;
          }
      return e;
    };
    const SolidMesh& sm = sim.world().all<SolidMesh>().at(0);
    auto width = [&] { return surfaceWidth(sm, 0); };
    const double e0 = waterEnergy(), w0 = width(), v0 = sm.volume;
    FrameReport rep;
    for (int f = 0; f < frames; ++f) rep = sim.stepFrame();
    recessions[latent] = (w0 - width()) / 2;
    const FrameReport::Solid& r = rep.solids.at(0);
    if (!latent) {
      EXPECT_LT(r.latentHeat, 0) << "no latent heat reported without it";
      EXPECT_NEAR(waterEnergy(), e0, 1e-9 * e0) << "without latent heat the still water keeps its heat";
      continue;
    }
    const double lost = v0 - sm.volume, needed = ice.latentHeat * ice.dynamics.density * lost, given = e0 - waterEnergy();
    std::printf("[heat] latent heat: the block lost %.4e m^3 (embedded), which needs %.1f J; the water gave %.1f J "
                "(%+.2f%%), the stats %.1f J, unmet %.3g J; melt released %.3e m^3\n", lost, needed, given,
                100 * (given / needed - 1), r.latentHeat, r.latentHeatUnmet, r.meltedVolume);
    EXPECT_GT(lost, 0);
    EXPECT_NEAR(given / r.latentHeat, 1.0, 1e-4) << "the water gave what the stats say";
    EXPECT_NEAR(given / needed, 1.0, 0.02) << "and that is what the block's lost volume needs";
    EXPECT_LT(r.latentHeatUnmet, 1e-9 * needed);
  }
  std::printf("[heat] faces receded %.4f m with latent heat, %.4f m without\n", recessions[1], recessions[0]);
  EXPECT_LT(recessions[1], 0.01) << "the heat came from cells outside the block's box";
}

// In water 5 K above melting, the heat the melt takes (latent heat on) cools the water at the block's faces
// toward the melting point (the still water has no conduction and no flow to bring more): the block melts
// less than without latent heat. Its nodes follow that water, so the front slows as the water nears the
// melting point and never asks for heat the water does not hold (unmet below 1% of what it took).
TEST(SolidHeat, WithLatentHeatABlockInWaterJustAboveMeltingMeltsLess) {
  const int frames = 32;  // 1.33 s
  double recession[2], melted[2], unmet = 0, taken = 0;
  for (int latent = 0; latent < 2; ++latent) {
    SceneDef s = iceInWater(278.15, 278.15, 0.2, 0.4);
    s.frames = frames;
    SolidDef& ice = s.solids[0];
    ice.dynamics.density = 917;
    ice.meltCoefficient = 4e-4;  // m/(s K): 2 mm/s at 5 K above melting
    if (latent) ice.latentHeat = 3.34e5;
    Simulation sim(s);
    const SolidMesh& sm = sim.world().all<SolidMesh>().at(0);
    auto width = [&] { return surfaceWidth(sm, 0); };
    const double w0 = width();
    FrameReport rep;
    for (int f = 0; f < frames; ++f) {
      rep = sim.stepFrame();
      if (f % 8 == 7)
        std::printf("[heat] latent %d t %.2f: receded %.4f m, melted %.3e m^3, latent %.1f J, unmet %.1f J\n", latent,
                    rep.time, (w0 - width()) / 2, rep.solids[0].meltedVolume, rep.solids[0].latentHeat,
                    rep.solids[0].latentHeatUnmet);
    }
    recession[latent] = (w0 - width()) / 2;
    melted[latent] = rep.solids[0].meltedVolume;
    if (latent) {
      unmet = rep.solids[0].latentHeatUnmet;
      taken = rep.solids[0].latentHeat;
    }
  }
  std::printf("[heat] 5 K above melting, 1.33 s: receded %.4f m with latent heat, %.4f m without; melted %.3e / %.3e m^3\n",
              recession[1], recession[0], melted[1], melted[0]);
  EXPECT_LT(recession[1], 0.9 * recession[0]);
  EXPECT_LT(melted[1], 0.9 * melted[0]);
  EXPECT_GT(taken, 0.0);
  EXPECT_LT(unmet, 0.01 * taken);
}

// Heat and melting resume: the same hash at 1 and 2 threads and after a resume mid-melt. The heat runs
// first in a substep, before anything rebuilds the mesh from the loaded level set: it reads phi from the
// level set (a mesh whose nodes did not change keeps the nodePhi it was built with) and rebuilds a mesh
// whose nodes did. Latent heat is on, so the heat the melt takes from the water is part of it.
TEST(SolidHeat, AWarmedBlockIsDeterministicAndResumes) {
  SceneDef s = iceInWater(333.15, 333.15, 0.2, 0.4);
  s.solids[0].latentHeat = 3.34e5;
  s.fluid.resolution = 12;
  s.frames = 4;
  test::expectSameHashAtOneAndTwoThreadsAndAfterAResume(s, 2);
}

}  // namespace
}  // namespace mb
