// Sheets that catch fire and burn into gas (paper sections VII and IX; systems/burn.cpp): the fire spreads
// by itself, faster up than down; the gas follows the area burnt; a non-flammable region stays; a sheet
// hung from burning pins falls; an unburnt sheet keeps the fire on its side.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <vector>

#include "components/divergence_source.h"
#include "components/fluid_domain.h"
#include "components/fuel.h"
#include "components/mac_velocity.h"
#include "components/shell.h"
#include "components/smoke_density.h"
#include "components/solid_motion.h"
#include "components/temperature.h"
#include "engine/core/simulation.h"
#include "tests/support/determinism.h"

namespace mb {
namespace {

// A vertical 0.6 m sheet in still air, 1 x 1.2 x 0.5 m open at the top, lit at its centre at t = 0.05 s.
SceneDef litSheet(int resolution) {
  SceneDef s;
  s.name = "lit_sheet";
  s.fps = 24;
  s.frames = 18;
  s.cfl = 2.0;
  s.fluid.size = Vec3d(1.0, 1.2, 0.5);
  s.fluid.resolution = resolution;
  s.fluid.boundary = {BoundaryKind::Wall, BoundaryKind::Wall, BoundaryKind::Wall,
                      BoundaryKind::Open, BoundaryKind::Wall, BoundaryKind::Wall};
  s.fluid.buoyancyDensity = 0.02;
  s.fluid.buoyancyTemperature = 0.004;
  s.fluid.vorticity = 0.3;
  FireDef f;
  f.flameSpeed = 0.3;
  f.reactionRate = 1.5;
  s.fire = f;
  ShellDef sh;
  sh.name = "sheet";
  sh.width = sh.height = 0.6;
  sh.center = Vec3d(0.5, 0.5, 0.25);
  sh.latticeSpacing = 0.05;
  sh.refinementLevels = 2;
  ShellCombustionDef c;
  c.heatTransferRate = 0.5;
  c.burnRate = 0.7;
  c.ignite.push_back({Vec3d::Zero(), 0.05, 0.03});
  sh.combustion = c;
  s.shells.push_back(sh);
  return s;
}

// Extent of the ignited points (Y > 0) in material coordinates: {min x, max x, min y, max y}.
std::array<double, 4> ignitedExtent(const Simulation& sim) {
  const ShellLevelSet& ls = const_cast<Simulation&>(sim).world().all<ShellLevelSet>().at(0);
  const ShellBurning& b = const_cast<Simulation&>(sim).world().all<ShellBurning>().at(0);
  std::array<double, 4> e{1e9, -1e9, 1e9, -1e9};
  for (int j = 0; j < b.reaction.ny; ++j)
    for (int i = 0; i < b.reaction.nx; ++i) {
      if (b.reaction(i, j, 0) <= 0) continue;
      const Vec2d x = ls.lattice.position(Vec2i(i, j));
      e = {std::min(e[0], x.x()), std::max(e[1], x.x()), std::min(e[2], x.y()), std::max(e[3], x.y())};
    }
  return e;
}

// Fig. 1's mechanism: lit at one point, the sheet heats from its own fire, which rises, so the burning
// region climbs faster than it spreads sideways and much faster than it creeps down.
TEST(Burn, ALitSheetBurnsByItselfFasterUpThanDownOrSideways) {
  SceneDef s = litSheet(32);
  Simulation sim(s);
  double lastArea = 0;
  for (int f = 0; f < s.frames; ++f) {
    const FrameReport r = sim.stepFrame();
    ASSERT_GE(r.solids[0].burntArea, lastArea) << "the burnt area only grows";
    lastArea = r.solids[0].burntArea;
  }
  const auto e = ignitedExtent(sim);
  const double up = e[3], down = -e[2], side = 0.5 * (e[1] - e[0]);
  std::printf("after %.2f s: front %.3f m up, %.3f m down, %.3f m sideways; burnt area %.4f m^2\n", sim.time(), up,
              down, side, lastArea);
  EXPECT_GT(up, 0.12) << "the fire spread upward";
  EXPECT_GT(up, 1.5 * side);
  EXPECT_GT(up, 3.0 * down);
  EXPECT_GT(lastArea, 0.0);
}

TEST(Burn, ASheetNeverHeatedNeverBurns) {
  SceneDef s = litSheet(16);
  s.shells[0].combustion->ignite.clear();
  s.frames = 12;
  Simulation sim(s);
  FrameReport r;
  for (int f = 0; f < s.frames; ++f) r = sim.stepFrame();
  EXPECT_EQ(r.solids[0].burntArea, 0.0);
  EXPECT_EQ(r.solids[0].fuelReleased, 0.0);
  EXPECT_EQ(r.fuelVolume, 0.0);
  const ShellBurning& b = sim.world().all<ShellBurning>().at(0);
  EXPECT_EQ(*std::max_element(b.reaction.data.begin(), b.reaction.data.end()), 0.0f);
  EXPECT_NEAR(r.solids[0].volume, 0.36, 1e-6);
}

// A sheet lit where it stands, fast, with an ignition temperature its fire cannot reach (so exactly the
// lit region burns), on a coarse fluid grid: the fuel its burning released over the whole burn is the
// set yield times the area it lost, for the whole sheet and for a disc of it.
TEST(Burn, TheFuelReleasedIsTheYieldTimesTheAreaBurnt) {
  for (const double radius : {1.0, 0.15}) {
    SceneDef s = litSheet(16);
    s.frames = 24;  // 1 s: the reaction completes in 0.5 s and the level set is positive after 1 s
    ShellCombustionDef& c = *s.shells[0].combustion;
    c.ignitionTemperature = 1e4;
    c.burnRate = 2.0;
    c.fuelYield = 0.05;
    c.ignite = {{Vec3d::Zero(), 0.0, radius}};
    Simulation sim(s);
    const double area0 = sim.world().all<SolidShell>().at(0).area;
    FrameReport r;
    for (int f = 0; f < s.frames; ++f) r = sim.stepFrame();
    const double lost = area0 - r.solids[0].volume;
    std::printf("lit radius %.2f m: area lost %.5f m^2, consumed %.5f m^2, fuel %.6f m^3 (yield x lost %.6f)\n", radius,
                lost, r.solids[0].burntArea, r.solids[0].fuelReleased, c.fuelYield * lost);
    EXPECT_GT(lost, radius > 0.5 ? 0.35 : 0.05);
    EXPECT_NEAR(r.solids[0].fuelReleased, c.fuelYield * lost, 0.05 * c.fuelYield * lost);
  }
}

// The gas enters as a divergence in the band around the burning sheet, which the projection turns into a
// net outflow of exactly that rate (with the fire's expansion off, density ratio 1, the band is its only
// source).
TEST(Burn, TheBurningBandHasANetOutflowOfTheGasReleased) {
  SceneDef s = litSheet(24);
  s.fire->densityRatio = 1.0;
  s.frames = 3;
  ShellCombustionDef& c = *s.shells[0].combustion;
  c.ignite = {{Vec3d::Zero(), 0.0, 0.2}};
  c.fuelYield = 0.2;
  Simulation sim(s);
  for (int f = 0; f < s.frames; ++f) sim.stepFrame();
  World& w = sim.world();
  const GridShape& g = w.require<FluidDomain>(sim.fluid()).shape;
  const MacVelocity& u = w.require<MacVelocity>(sim.fluid());
  const Array3f& src = w.require<DivergenceSource>(sim.fluid()).value;
  const double rate = w.all<ShellBurning>().at(0).gasRate;
  double outflow = 0, sourced = 0;
  int cells = 0;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        if (src(i, j, k) <= 0) continue;
        ++cells;
        sourced += src(i, j, k) * g.dx * g.dx * g.dx;
        outflow += ((u.u(i + 1, j, k) - u.u(i, j, k)) + (u.v(i, j + 1, k) - u.v(i, j, k)) + (u.w(i, j, k + 1) - u.w(i, j, k))) *
                   g.dx * g.dx;
      }
  std::printf("band of %d cells: gas %.5f m^3/s, sourced %.5f, net outflow %.5f m^3/s\n", cells, rate, sourced, outflow);
  ASSERT_GT(rate, 0.0);
  EXPECT_NEAR(sourced, rate, 1e-5 * rate);
  EXPECT_NEAR(outflow, rate, 0.02 * rate);
}

// Fig. 12: a square made non-flammable by a CSG union with a fixed shape. The sheet lit everywhere burns
// away around it; the square keeps its area exactly, and once the rest has burnt no more fuel comes.
TEST(Burn, TheNonFlammableRegionKeepsItsAreaAndSourcesNoFuel) {
  SceneDef s = litSheet(16);
  s.frames = 24;
  ShellDef& sh = s.shells[0];
  ShapeDef square;
  square.kind = ShapeKind::Box;
  square.center = Vec3d(0.1, 0.1, 0);
  square.halfExtents = Vec3d(0.1, 0.1, 1.0);
  sh.keep = square;
  ShellCombustionDef& c = *sh.combustion;
  c.ignitionTemperature = 1e4;
  c.burnRate = 2.0;
  c.ignite = {{Vec3d::Zero(), 0.0, 1.0}};
  Simulation sim(s);
  FrameReport r;
  double fuelAtHalf = -1;
  for (int f = 0; f < s.frames; ++f) {
    r = sim.stepFrame();
    if (f == 14) fuelAtHalf = r.solids[0].fuelReleased;  // t = 0.625 s: the reaction ended at 0.5 s
  }
  const double keptArea = 0.2 * 0.2;
  std::printf("area left %.8f m^2 (kept square %.8f), fuel %.6f m^3 (yield x burnt %.6f)\n", r.solids[0].volume,
              keptArea, r.solids[0].fuelReleased, c.fuelYield * (0.36 - keptArea));
  EXPECT_NEAR(r.solids[0].volume, keptArea, 1e-5 * keptArea);
  EXPECT_NEAR(r.solids[0].fuelReleased, c.fuelYield * (0.36 - keptArea), 0.01 * c.fuelYield * (0.36 - keptArea));
  EXPECT_EQ(r.solids[0].fuelReleased, fuelAtHalf) << "no fuel after the flammable part has burnt";
  const ShellLevelSet& ls = sim.world().all<ShellLevelSet>().at(0);
  const ShellBurning& b = sim.world().all<ShellBurning>().at(0);
  for (int j = 0; j < b.reaction.ny; ++j)
    for (int i = 0; i < b.reaction.nx; ++i) {
      const Vec2d x = ls.lattice.position(Vec2i(i, j));
      if (std::abs(x.x() - 0.1) < 0.1 && std::abs(x.y() - 0.1) < 0.1) ASSERT_EQ(b.reaction(i, j, 0), 0.0f);
    }
}

// Fig. 1 at the smallest size: a cloth sheet of 0.8 m pinned at its four corners over an 8-cell box,
// lit at its corners when `lit`.
SceneDef pinnedSheet(bool lit) {
  SceneDef s;
  s.name = "pinned";
  s.fps = 24;
  s.frames = 18;
  s.maxDt = 1.0 / 120.0;
  s.fluid.size = Vec3d(1.2, 1.2, 1.2);
  s.fluid.origin = Vec3d(-0.6, 0.0, -0.6);
  s.fluid.resolution = 8;
  s.output.vdb = false;
  ShellDef sh;
  sh.name = "sheet";
  sh.width = sh.height = 0.8;
  sh.center = Vec3d(0, 1.0, 0);
  sh.uAxis = Vec3d::UnitX();
  sh.vAxis = Vec3d::UnitZ();
  sh.latticeSpacing = 0.05;
  sh.refinementLevels = 1;
  ClothDef cl;
  cl.density = 0.1;
  cl.stretchStiffness = 500;
  cl.massDamping = 1.0;
  cl.pins = {{-0.4, -0.4, 0}, {0.4, -0.4, 0}, {-0.4, 0.4, 0}, {0.4, 0.4, 0}};
  sh.cloth = cl;
  ShellCombustionDef c;
  c.ignitionTemperature = 1e4;  // only the lit corners burn
  c.burnRate = 4.0;             // complete after 0.25 s
  if (lit)
    for (const Vec3d& p : cl.pins) c.ignite.push_back({p, 0.0, 0.12});
  sh.combustion = c;
  s.shells.push_back(sh);
  return s;
}

// Fig. 1: a cloth sheet pinned at its four corners, lit at the corners. Once the material at the pins
// has burnt the pins hold nothing and the sheet falls; the same sheet unlit hangs where it was.
TEST(Burn, ASheetPinnedAtItsCornersFallsOnceTheMaterialAtThePinsHasBurnt) {
  double drop[2];
  for (int lit = 0; lit < 2; ++lit) {
    const SceneDef s = pinnedSheet(lit != 0);
    Simulation sim(s);
    auto centreHeight = [&] {
      const ShellMotion& m = sim.world().all<ShellMotion>().at(0);
      double y = 0;
      for (std::size_t i = 1; i < m.x.size(); i += 3) y += m.x[i];
      return y / double(m.x.size() / 3);
    };
    const double y0 = centreHeight();
    for (int f = 0; f < s.frames; ++f) sim.stepFrame();
    drop[lit] = y0 - centreHeight();
  }
  std::printf("centre of mass dropped %.3f m unlit, %.3f m with the corners burnt (t = 0.75 s)\n", drop[0], drop[1]);
  EXPECT_LT(drop[0], 0.2) << "hangs from its pins";
  // Free fall from t = 0.25 s to 0.75 s is 1.2 m. The sheet falls flat, and the air under it (two-way, the
  // default for cloth) holds it near its terminal speed, 1.2-1.6 m/s (TwoWayCoupling.AFallingSheetIsHeldUp
  // ByTheAir): measured 0.52 m (more than 0.6 one way, where only the damping slowed it).
  EXPECT_GT(drop[1], 0.4);
}

// A bake of a burning cloth resumes from whichever frame it stopped at. The first substep after a load
// evolves the loaded phi before the remesh, so a load right before the sheet loses nodes found the
// motion of the loaded mesh beside a mesh of fewer nodes and stopped the run (Fig. 1 at the paper's size
// from its frame-41 checkpoint). Each frame's checkpoint, loaded into a fresh simulation and stepped one
// frame, reaches the straight run's hash of the next frame.
TEST(Burn, ABurningClothResumesFromEveryFrame) {
  SceneDef s = pinnedSheet(true);
  s.frames = 9;  // the corners burn away in frames 5-7 (burn rate 4: Y reaches Ymax at 0.25 s)
  Simulation a(s);
  std::vector<StateArchive> saved;
  std::vector<std::uint64_t> hash;
  std::vector<std::size_t> nodes;
  for (int f = 0; f < s.frames; ++f) {
    saved.push_back(a.saveState());
    hash.push_back(a.stepFrame().stateHash);
    nodes.push_back(a.world().all<SolidShell>().at(0).mesh.nodeCount());
  }
  ASSERT_LT(nodes.back(), nodes.front()) << "the sheet lost nodes within the run";
  for (int f = 1; f < s.frames; ++f) {
    Simulation b(s);
    b.loadState(saved[f]);
    std::uint64_t h = 0;
    EXPECT_NO_THROW(h = b.stepFrame().stateHash) << "resumed after frame " << f;
    EXPECT_EQ(h, hash[f]) << "resumed after frame " << f << " (" << nodes[f - 1] << " -> " << nodes[f] << " nodes)";
  }
}

// A horizontal sheet across the whole 1 m box, 0.3 m above a fuel burner, with the given ignition
// temperature; open below and above.
SceneDef sheetOverABurner(double ignitionTemperature) {
  SceneDef s;
  s.name = "ceiling";
  s.fps = 24;
  s.frames = 24;
  s.cfl = 2.0;
  s.fluid.size = Vec3d(1.0, 1.0, 1.0);
  s.fluid.resolution = 20;
  s.fluid.boundary = {BoundaryKind::Wall, BoundaryKind::Wall, BoundaryKind::Open,
                      BoundaryKind::Open, BoundaryKind::Wall, BoundaryKind::Wall};
  s.fluid.buoyancyDensity = 0.02;
  s.fluid.buoyancyTemperature = 0.004;
  s.fire = FireDef{};
  SourceDef burner;
  burner.name = "burner";
  burner.kind = SourceKind::Fuel;
  burner.shape.kind = ShapeKind::Sphere;
  burner.shape.center = Vec3d(0.5, 0.2, 0.5);
  burner.shape.radius = 0.08;
  burner.rate = 0.02;
  burner.velocity = Vec3d(0, 0.5, 0);
  burner.temperature = 700;
  s.sources.push_back(burner);
  ShellDef sh;
  sh.name = "ceiling";
  sh.width = sh.height = 1.0;
  sh.center = Vec3d(0.5, 0.5, 0.5);
  sh.uAxis = Vec3d::UnitX();
  sh.vAxis = Vec3d::UnitZ();
  sh.latticeSpacing = 0.05;
  sh.refinementLevels = 1;
  ShellCombustionDef c;
  c.ignitionTemperature = ignitionTemperature;
  sh.combustion = c;
  s.shells.push_back(sh);
  return s;
}

// An unburnt sheet across the whole domain above a burner: the flames, their heat and their smoke stay
// below it (the shell closes the faces it crosses, and no advection interpolates across it).
TEST(Burn, AnUnburntSheetKeepsTheFireOnItsSide) {
  const SceneDef s = sheetOverABurner(1e4);  // it never catches fire
  Simulation sim(s);
  for (int f = 0; f < s.frames; ++f) sim.stepFrame();
  World& w = sim.world();
  const GridShape& g = w.require<FluidDomain>(sim.fluid()).shape;
  const Array3f& T = w.require<Temperature>(sim.fluid()).value;
  const Array3f& smoke = w.require<SmokeDensity>(sim.fluid()).value;
  const Array3f& fuel = w.require<Fuel>(sim.fluid()).phi;
  double hotBelow = 0, hotAbove = 0, smokeBelow = 0, smokeAbove = 0, fuelAbove = 1e9;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const bool above = g.cellCenter(i, j, k).y() > 0.5;
        const double dT = T(i, j, k) - 293.15;
        (above ? hotAbove : hotBelow) = std::max(above ? hotAbove : hotBelow, dT);
        (above ? smokeAbove : smokeBelow) += smoke(i, j, k);
        if (above) fuelAbove = std::min(fuelAbove, double(fuel(i, j, k)));
      }
  std::printf("below the sheet: %.0f K above ambient, smoke %.3f; above: %.3f K, smoke %.2e, fuel phi >= %.3f m\n",
              hotBelow, smokeBelow, hotAbove, smokeAbove, fuelAbove);
  ASSERT_GT(hotBelow, 300.0) << "the fire burns below";
  ASSERT_GT(smokeBelow, 1.0);
  EXPECT_LT(hotAbove, 1.0);
  EXPECT_LT(smokeAbove, 1e-3 * smokeBelow);
  EXPECT_GT(fuelAbove, 0.0);
  EXPECT_EQ(w.all<ShellBurning>().at(0).totals[0], 0.0) << "the sheet did not catch fire";
}

// Ignition by any hot source of the scene: the same sheet at the paper's ignition temperature catches fire
// from the burner's flames, first right above the burner.
TEST(Burn, ASheetCatchesFireFromTheFlamesOfABurnerBelowIt) {
  SceneDef s = sheetOverABurner(506.0);
  Simulation sim(s);
  const ShellLevelSet& ls = sim.world().all<ShellLevelSet>().at(0);
  const ShellBurning& b = sim.world().all<ShellBurning>().at(0);
  double firstTime = -1;
  Vec2d first = Vec2d::Zero();
  for (int f = 0; f < s.frames && firstTime < 0; ++f) {
    sim.stepFrame();
    double sx = 0, sy = 0;
    int n = 0;
    for (int j = 0; j < b.reaction.ny; ++j)
      for (int i = 0; i < b.reaction.nx; ++i)
        if (b.reaction(i, j, 0) > 0) {
          const Vec2d x = ls.lattice.position(Vec2i(i, j));
          sx += x.x();
          sy += x.y();
          ++n;
        }
    if (n) {
      firstTime = sim.time();
      first = Vec2d(sx / n, sy / n);
    }
  }
  ASSERT_GT(firstTime, 0.0) << "the sheet caught fire";
  std::printf("the sheet caught fire at %.3f s, first at material (%.3f, %.3f) m (the burner below (0, 0))\n", firstTime,
              first.x(), first.y());
  EXPECT_LT(first.norm(), 0.15);
}

TEST(Burn, BurningIsDeterministicAndResumes) {
  SceneDef s = litSheet(16);
  s.frames = 8;
  s.shells[0].combustion->ignite = {{Vec3d::Zero(), 0.0, 0.1}};
  s.shells[0].combustion->burnRate = 3.0;  // some of the sheet burns away within the run
  test::expectSameHashAtOneAndTwoThreadsAndAfterAResume(s, 5);
}

}  // namespace
}  // namespace mb
