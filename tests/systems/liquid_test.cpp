// The liquid through the engine (paper section VI): the particle level set on a free-surface flow, the
// validation modes with a prescribed velocity, sources and sinks, and the liquid's state in checkpoints.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <vector>
#include <algorithm>

#include "components/fluid_domain.h"
#include "components/liquid.h"
#include "components/mac_velocity.h"
#include "engine/core/simulation.h"
#include "engine/levelset/geometry.h"
#include "engine/levelset/shape.h"
#include "engine/scene/scene_json.h"
#include "tests/support/determinism.h"
#include "systems/liquid_systems.h"

namespace mb {
namespace {

SceneDef scene(const char* name) { return loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/" + name + ".json"); }

double maxFaceSpeed(World& w, Entity fluid) {
  const MacVelocity& v = w.require<MacVelocity>(fluid);
  double m = 0;
  for (const Array3f* a : {&v.u, &v.v, &v.w})
    for (float x : a->data) m = std::max(m, double(std::abs(x)));
  return m;
}

// A closed tank with a pool `depth` cells deep (default: its surface 0.3 of the way up from a cell centre).
SceneDef stillPool(bool particles, double depth = 6.5 + 0.3) {
  SceneDef s;
  s.name = "pool";
  s.fps = 48;
  s.frames = 100;
  s.maxDt = 1.0 / 48;
  s.fluid.size = Vec3d(1, 1, 1);
  s.fluid.resolution = 16;
  s.fluid.boundary.fill(BoundaryKind::Wall);
  LiquidDef& l = s.liquid.emplace();
  ShapeDef box;
  box.kind = ShapeKind::Box;
  const double h = depth / 16.0;
  box.center = Vec3d(0.5, h - 1.0, 0.5);
  box.halfExtents = Vec3d(1.0, 1.0, 1.0);  // from below the tank up to height h, wider than the tank
  l.shape = box;
  l.particles = particles;
  l.particlesPerCell = 16;
  return s;
}

TEST(Liquid, StillPoolStaysStill) {
  SceneDef s = stillPool(true);
  const double h = (6.5 + 0.3) / 16.0;
  Simulation sim(s);
  const double v0 = sim.stepFrame().liquidVolume;
  double vmax = 0;
  for (int f = 1; f < s.frames; ++f) vmax = std::max(vmax, sim.stepFrame().maxVelocity);
  const double scale = std::sqrt(9.81 * h);
  std::printf("still pool: max |u| over 100 steps %.3g m/s = %.3g sqrt(g h); volume %+.3g%%\n", vmax, vmax / scale,
              100 * (sim.stepFrame().liquidVolume / v0 - 1));
  EXPECT_LT(vmax, 1e-3 * scale);
}

// A pool whose surface lies on a row of cell centres (phi = 0 there, then +-1e-9 dx after the first
// substep, so that row's cells are liquid and air in a random pattern). With theta clamped face by face a
// liquid cell of that row put 1/thetaMin on its face to the air above and on its faces to the air cells
// beside it alike, its pressure missed the hydrostatic value by a fifth, and the row fell at a fifth of
// gravity each substep: 0.156 m/s 6.5 cells deep, 0.152 m/s 2.5 cells deep (0.078 and 0.12 sqrt(g h)). The
// clamp per cell (ghostFluidCellPhi) lifts the whole cell's surface instead: 2.2e-3 m/s with thetaMin
// 1e-3 (1.1e-3 / 1.8e-3 sqrt(g h)), 2.5e-4 with 1e-4.
TEST(Liquid, AStillPoolWhoseSurfaceLiesOnARowOfCellCentresStaysStill) {
  for (const double depth : {6.5, 2.5}) {
    SceneDef s = stillPool(true, depth);
    const double h = depth / 16.0;
    Simulation sim(s);
    const double v0 = sim.stepFrame().liquidVolume;
    double vmax = 0;
    for (int f = 1; f < s.frames; ++f) vmax = std::max(vmax, sim.stepFrame().maxVelocity);
    const double scale = std::sqrt(9.81 * h);
    std::printf("surface on the centres, %.1f cells deep: max |u| over 100 steps %.3g m/s = %.3g sqrt(g h); volume %+.3g%%\n",
                depth, vmax, vmax / scale, 100 * (sim.stepFrame().liquidVolume / v0 - 1));
    EXPECT_LT(vmax, 1e-3 * scale) << depth << " cells deep";
  }
}

// A column of water standing on a pool and reaching up through the tank's open top falls into the pool:
// from 0.4 s on (free fall from the top takes 0.45 s; the column's top leaves the top at once) no liquid is
// left in the upper half of the tank, and at 0.5 s the tank holds the liquid it started with (level set +
// spray, within the 2% a 24-cell tank loses to the numerics in that time). Air flows in at the top, not
// liquid (OpenSideInflow): with the top's zero-gradient extension alone the column hung from the top while
// it fell, fed by its own inflow, and the tank kept filling (ball_pool.json's splash jet left such a
// thread). Later, the impact throws a jet back up to the top at 18 m/s (faces after 0.55 s; not checked).
TEST(Liquid, AColumnReachingTheOpenTopFallsIntoThePoolAndNothingMoreComesIn) {
  SceneDef s;
  s.name = "column";
  s.fps = 24;
  s.frames = 12;  // 0.5 s
  s.fluid.size = Vec3d(1, 1, 1);
  s.fluid.resolution = 24;
  s.fluid.boundary.fill(BoundaryKind::Wall);
  s.fluid.boundary[int(Side::YMax)] = BoundaryKind::Open;
  LiquidDef& l = s.liquid.emplace();
  ShapeDef pool, column, both;
  pool.kind = column.kind = ShapeKind::Box;
  pool.center = Vec3d(0.5, -0.7, 0.5);  // up to 0.3 m, wider than the tank
  pool.halfExtents = Vec3d(1.0, 1.0, 1.0);
  column.center = Vec3d(0.5, 1.0, 0.5);  // 0.125 m square, from the pool to beyond the top
  column.halfExtents = Vec3d(0.0625, 0.75, 0.0625);
  both.kind = ShapeKind::Union;
  both.children = {pool, column};
  l.shape = both;
  l.particlesPerCell = 16;
  Simulation sim(s);
  const GridShape& g = sim.world().require<FluidDomain>(sim.fluid()).shape;
  const Array3f& phi = sim.world().require<LiquidLevelSet>(sim.fluid()).phi;
  const double v0 = liquidVolume(sim.world(), sim.fluid());
  int upper = 0;  // liquid cells in the upper half, summed over the frames from 0.4 s
  double vmax = 0;
  while (sim.frame() < s.frames) {
    const FrameReport rep = sim.stepFrame();
    vmax = std::max(vmax, rep.maxVelocity);
    if (rep.time < 0.4) continue;
    for (int k = 0; k < g.nz; ++k)
      for (int j = g.ny / 2; j < g.ny; ++j)
        for (int i = 0; i < g.nx; ++i) upper += phi(i, j, k) < 0;
  }
  const double v = liquidVolume(sim.world(), sim.fluid()) + sprayVolume(sim.world(), sim.fluid(), l.particlesPerCell);
  std::printf("column into the pool: liquid cells in the upper half from 0.4 s %d, liquid + spray at 0.5 s %+.2f%% of "
              "the start (pool 0.3 m^3 + column 0.0109 m^3), fastest face %.1f m/s (the fall from the top: 4.4)\n",
              upper, 100 * (v / v0 - 1), vmax);
  EXPECT_EQ(upper, 0);
  EXPECT_NEAR(v / v0, 1.0, 0.02);
}

// What one dam-break run (32 x 16 x 16, the shipped scene's 2 s) did to the liquid's volume, relative to the
// volume at t = 0: the level set's own and with the spray (removed particles, each 1/particles_per_cell of
// a cell: still liquid, in flight).
struct DamBreakVolumes {
  double worstCollapse = 0;   // level set, first 0.5 s
  double worst = 0;           // level set, 2 s
  double worstWithSpray = 0;  // level set + spray, 2 s
  double final = 0, finalWithSpray = 0, sprayMax = 0, vmax = 0;
  double wallSeconds = 0;
};

DamBreakVolumes runDamBreak(bool volumeControl, bool countSpray = true) {
  SceneDef s = scene("dam_break");
  s.fluid.resolution = 32;  // 32 x 16 x 16; the shipped scene is 64 x 32 x 32
  s.liquid->volumeControl.enabled = volumeControl;
  s.liquid->volumeControl.countSpray = countSpray;
  // The gains the dam break used to ship with (k_P dt about 1 at max_dt); the shipped scene has no control.
  s.liquid->volumeControl.proportionalGain = 50;
  s.liquid->volumeControl.integralGain = 625;
  const auto t0 = std::chrono::steady_clock::now();
  Simulation sim(s);
  const double v0 = liquidVolume(sim.world(), sim.fluid());
  DamBreakVolumes r;
  while (sim.frame() < s.frames) {  // 2 s
    const FrameReport rep = sim.stepFrame();
    const double spray = sprayVolume(sim.world(), sim.fluid(), s.liquid->particlesPerCell);
    const double change = rep.liquidVolume / v0 - 1, withSpray = (rep.liquidVolume + spray) / v0 - 1;
    if (rep.time <= 0.5 + 1e-9) {
      r.worstCollapse = std::max(r.worstCollapse, std::abs(change));
      r.vmax = std::max(r.vmax, rep.maxVelocity);
    }
    r.worst = std::max(r.worst, std::abs(change));
    r.worstWithSpray = std::max(r.worstWithSpray, std::abs(withSpray));
    r.sprayMax = std::max(r.sprayMax, spray / v0);
    r.final = change;
    r.finalWithSpray = withSpray;
  }
  r.wallSeconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("dam break 32x16x16, volume control %s: level set worst %.2f%% over the first 0.5 s, %.2f%% over 2 s "
              "(final %+.2f%%); level set + spray worst %.2f%% (final %+.2f%%), spray at most %.2f%%; %.1f s\n",
              volumeControl ? (countSpray ? "on (level set + spray)" : "on (level set alone)") : "off",
              100 * r.worstCollapse, 100 * r.worst, 100 * r.final, 100 * r.worstWithSpray,
              100 * r.finalWithSpray, 100 * r.sprayMax, r.wallSeconds);
  return r;
}

// The dam break over 2 s, both ways. Without volume control (the shipped scene) the particle level set
// alone keeps the collapse (first 0.5 s) within 0.9%; over 2 s the level set's worst is 1.9% and level
// set plus spray 2.2% (a gain at the end: +1.0% in the level set, 1.1% in the spray). Variants of the
// method that should be equivalent (an RK2 or an Euler trace for the face residual) move these single
// runs of a splash by about a point, so the bound is 3%: the 1% is not met. With the node change
// alone (no face residual, engine/fluid/velocity.h) the same run lost 6.3% (3.1% with the spray). With
// volume control (Kim et al. 2007, a PI controller on the liquid plus the spray; available, off in the
// shipped scenes) the liquid stays within 1%; the controller hides the method's own error, which is why
// the uncontrolled run is bounded first.
TEST(Liquid, DamBreakKeepsItsVolumeWithin1PercentOver2sWithVolumeControl) {
  const DamBreakVolumes off = runDamBreak(false);
  EXPECT_LT(off.worstCollapse, 0.012);
  EXPECT_LT(off.worstWithSpray, 0.03);
  EXPECT_LT(off.worst, 0.03);
  // The column collapsed: its front ran at about the free-fall speed of its height.
  EXPECT_GT(off.vmax, 0.5 * std::sqrt(2 * 9.81 * 0.6));

  const DamBreakVolumes on = runDamBreak(true);
  EXPECT_LT(on.worstWithSpray, 0.01);
  EXPECT_LT(on.worstCollapse, 0.01);
  EXPECT_GT(on.vmax, 0.5 * std::sqrt(2 * 9.81 * 0.6));

  // Controlling the level set alone (count_spray false) keeps the surface's own volume within 1% instead;
  // the spray then comes on top of it (printed).
  const DamBreakVolumes surface = runDamBreak(true, false);
  EXPECT_LT(surface.worst, 0.01);
}

// The controller's step (Kim et al. 2007): no divergence at the target, expansion below it and
// contraction above it, the integral carries a steady error, and dividing by 1 + x makes c (1 + x) exactly
// the PI law; a target under one cell (a scene still dry) asks for nothing.
TEST(Liquid, VolumeControllerStep) {
  LiquidVolumeControlDef def;
  def.proportionalGain = 40;
  def.integralGain = 400;
  LiquidVolumeControl st;
  st.target() = 2.0;
  EXPECT_EQ(volumeControlDivergence(def, 1e-3, 2.0, 0.01, st), 0.0);
  EXPECT_EQ(st.integral(), 0.0);
  EXPECT_EQ(st.measured(), 2.0);
  const double c1 = volumeControlDivergence(def, 1e-3, 1.9, 0.01, st);  // 5% short
  const double x = 1.9 / 2.0 - 1;
  EXPECT_NEAR(st.integral(), x * 0.01, 1e-15);
  EXPECT_NEAR(c1 * (1 + x), -(40 * x + 400 * x * 0.01), 1e-12);
  EXPECT_GT(c1, 0.0);
  const double c2 = volumeControlDivergence(def, 1e-3, 1.9, 0.01, st);  // still short: the integral grows
  EXPECT_GT(c2, c1);
  LiquidVolumeControl over;
  over.target() = 2.0;
  EXPECT_LT(volumeControlDivergence(def, 1e-3, 2.1, 0.01, over), 0.0);
  LiquidVolumeControl dry;
  EXPECT_EQ(volumeControlDivergence(def, 1e-3, 0.5, 0.01, dry), 0.0);
  EXPECT_EQ(dry.integral(), 0.0);
  EXPECT_EQ(dry.measured(), 0.5);
}

// The stream of liquid_stream at 24 cells for one second, and the liquid its source lets in by time t:
// the inflow through its cross-section at its speed (the source region itself is liquid too).
SceneDef streamScene() {
  SceneDef s = scene("liquid_stream");
  s.fluid.resolution = 24;
  s.frames = 24;
  return s;
}
double inflowVolume(const SourceDef& src, double t) {
  return std::numbers::pi * src.shape.radius * src.shape.radius * src.velocity.norm() * t;
}

// With volume control on, a source's inflow and a still pool are left alone: the target follows what the
// source adds (so the stream still fills at its inflow rate and ends at its target), and a pool at rest
// stays at rest.
TEST(Liquid, VolumeControlFollowsASourceAndLeavesAStillPoolStill) {
  SceneDef s = streamScene();
  s.liquid->volumeControl.enabled = true;
  s.liquid->volumeControl.proportionalGain = 40;
  s.liquid->volumeControl.integralGain = 400;
  const SourceDef src = s.sources.at(0);
  Simulation sim(s);
  double v1 = 0;
  for (int f = 0; f < 24; ++f) v1 = sim.stepFrame().liquidVolume;
  const double expected = inflowVolume(src, sim.time());
  LiquidVolumeControl& vc = sim.world().require<LiquidVolumeControl>(sim.fluid());
  const double withSpray = controlledLiquidVolume(sim.world(), sim.fluid(), *s.liquid);
  std::printf("stream with volume control: %.5f m^3 (with spray %.5f) after %.2f s, target %.5f, inflow area x speed "
              "x t = %.5f\n", v1, withSpray, sim.time(), vc.target(), expected);
  // The target grew with the inflow (and the source region's first fill), not with what the jet's level
  // set loses near the source and the emission refills; the liquid follows the target.
  EXPECT_NEAR(vc.target() / expected, 1.0, 0.15);
  EXPECT_NEAR(withSpray / vc.target(), 1.0, 0.02);
  EXPECT_GT(v1 / expected, 0.5);

  SceneDef p = stillPool(true);
  p.liquid->volumeControl.enabled = true;
  p.liquid->volumeControl.proportionalGain = 40;
  p.liquid->volumeControl.integralGain = 400;
  const double h = (6.5 + 0.3) / 16.0;
  Simulation pool(p);
  double vmax = 0;
  for (int f = 0; f < p.frames; ++f) vmax = std::max(vmax, pool.stepFrame().maxVelocity);
  std::printf("still pool with volume control: max |u| over 100 steps %.3g sqrt(g h)\n", vmax / std::sqrt(9.81 * h));
  EXPECT_LT(vmax, 1e-3 * std::sqrt(9.81 * h));
}

// The surge front of a collapsing column against Martin & Moyce 1952 (a column a wide and 2a high,
// n^2 = 2, against the end wall of a dry tank): Z = x_front / a at T = t sqrt(2 g / a), the values of their
// tables as reproduced in the particle-method literature (Koshizuka & Oka 1996 compare against the same
// points); not re-read from the primary source. a = 8 cells; a slab 8 cells deep with walls on all sides
// (the flow is two-dimensional). The front is where phi crosses zero along the floor's first row of
// cells, the mean over the slab's depth. No volume control: the volume it keeps is printed.
TEST(Liquid, DamBreakFrontFollowsMartinAndMoyceWithoutVolumeControl) {
  static constexpr double kT[] = {0.41, 0.84, 1.19, 1.43, 1.63, 1.83, 1.98, 2.20, 2.32, 2.51, 2.65, 2.83, 2.98, 3.11, 3.33};
  static constexpr double kZ[] = {1.11, 1.22, 1.44, 1.67, 1.89, 2.11, 2.33, 2.56, 2.78, 3.00, 3.22, 3.44, 3.67, 3.89, 4.11};
  SceneDef s = scene("dam_break");
  s.fluid.size = Vec3d(2.0, 1.0, 0.25);
  s.fluid.resolution = 64;  // dx = 1/32
  s.liquid->volumeControl.enabled = false;
  const double a = 0.25, dx = 2.0 / 64;
  ShapeDef column;
  column.kind = ShapeKind::Box;
  column.center = Vec3d(a / 2 - 0.5, a - 0.5, 0.125);  // x in [-0.5, a], y in [-0.5, 2a]: against x- and the floor
  column.halfExtents = Vec3d(0.5 + a / 2, 0.5 + a, 0.5);
  s.liquid->shape = column;
  s.fps = 120;
  const double tEnd = 3.4 / std::sqrt(2 * 9.81 / a);
  s.frames = int(std::ceil(tEnd * s.fps));
  Simulation sim(s);
  const double v0 = liquidVolume(sim.world(), sim.fluid());
  auto front = [&]() {
    const Array3f& phi = sim.world().require<LiquidLevelSet>(sim.fluid()).phi;
    double sum = 0;
    for (int k = 0; k < phi.nz; ++k) {
      int i = -1;
      for (int c = 0; c < phi.nx; ++c)
        if (phi(c, 0, k) < 0) i = c;
      double x = 0;
      if (i >= 0) {
        x = (i + 0.5) * dx;
        if (i + 1 < phi.nx) x += dx * phi(i, 0, k) / (phi(i, 0, k) - phi(i + 1, 0, k));
      }
      sum += x;
    }
    return sum / phi.nz / a;
  };
  std::vector<double> T{0.0}, Z{front()};
  double worstVolume = 0;
  while (sim.frame() < s.frames) {
    const FrameReport r = sim.stepFrame();
    T.push_back(r.time * std::sqrt(2 * 9.81 / a));
    Z.push_back(front());
    worstVolume = std::max(worstVolume, std::abs(r.liquidVolume / v0 - 1));
  }
  double worst = 0, worstLag = 0, worstLate = 0;
  std::printf("dam break front (n^2 = 2, a = 8 cells), T: Z simulated / Martin & Moyce\n");
  for (std::size_t n = 0; n < std::size(kT); ++n) {
    std::size_t q = 1;
    while (q + 1 < T.size() && T[q] < kT[n]) ++q;
    const double f = std::clamp((kT[n] - T[q - 1]) / (T[q] - T[q - 1]), 0.0, 1.0);
    const double z = Z[q - 1] + f * (Z[q] - Z[q - 1]);
    const double dev = z / kZ[n] - 1;
    worst = std::max(worst, std::abs(dev));
    worstLag = std::max(worstLag, -dev);
    if (kT[n] >= 1.9) worstLate = std::max(worstLate, std::abs(dev));
    std::printf("  %.2f: %.2f / %.2f (%+.1f%%)\n", kT[n], z, kZ[n], 100 * (z / kZ[n] - 1));
  }
  std::printf("front: worst deviation %.1f%% (from T = 1.98 on %.1f%%); level set volume within %.2f%% to T = 3.4\n",
              100 * worst, 100 * worstLate, 100 * worstVolume);
  // The guard is that no viscosity buys the volume: a front slowed by it lags the measurements, so no
  // point may lag by more than 10%. From T = 1.98 on, the surge is within 10% either way. Before that the
  // inviscid front runs ahead of Martin and Moyce's (their column took time to leave the gate): at a = 16
  // cells the method of 760a52c (whose thin tip the advection ate) leads by 14.4% at T = 1.19 and this one
  // by 16.4%; at a = 8 cells it led by 9.9% only because the coarse grid lost the tip, and now 14.1%
  // (docs/VALIDATION.md). The early lead is bounded by that converged figure.
  EXPECT_LT(worstLag, 0.10);
  EXPECT_LT(worstLate, 0.10);
  EXPECT_LT(worst, 0.20);
}

// The film the dam break leaves on the floor, at rest: two cells thick or less, through the whole engine
// (particles, reinitialization, ghost-fluid projection with the walls' stencils). It stays still and keeps
// its volume, so the thin film itself is not where the dam break loses liquid.
TEST(Liquid, AStillFilmOneToTwoCellsThickKeepsItsVolume) {
  for (const double cells : {1.3, 1.7, 2.3}) {
    SceneDef s = scene("dam_break");
    s.fluid.resolution = 32;
    s.frames = 24;
    const double dx = s.fluid.size.x() / s.fluid.resolution, h = cells * dx;
    ShapeDef film;
    film.kind = ShapeKind::Box;
    film.center = Vec3d(1.0, h - 1.0, 0.5);
    film.halfExtents = Vec3d(2.0, 1.0, 2.0);
    s.liquid->shape = film;
    Simulation sim(s);
    const double v0 = sim.stepFrame().liquidVolume;
    double worst = 0, vmax = 0;
    while (sim.frame() < s.frames) {
      const FrameReport r = sim.stepFrame();
      worst = std::max(worst, std::abs(r.liquidVolume / v0 - 1));
      vmax = std::max(vmax, r.maxVelocity);
    }
    std::printf("still film %.1f cells: worst volume change %.2e, max |u| %.2e m/s over 0.5 s\n", cells, worst, vmax);
    EXPECT_LT(worst, 1e-4);
    EXPECT_LT(vmax, 1e-3 * std::sqrt(9.81 * h));
  }
}

// A tank whose surface starts tilted (+-1.2 cells from wall to wall, 0.5 m across, 32 cells) sloshes
// without breaking: the particle level set, the walls and the floor film keep its volume (measured, level
// set + spray: worst +0.26% 3 cells deep over 1.5 s, +0.016% 12 cells deep over 0.5 s; at 40 cells over 2 s
// +0.17% and +0.04%; bound 0.5%), so the tap's and the dam break's losses belong to jets landing and waves
// breaking, not to the free surface as such. The deep tank (amplitude a tenth of
// its depth) also swings as linear theory says: a tilt is the sum over odd n of cosine modes of amplitude
// 1 / n^2, each with omega_n^2 = g k_n tanh(k_n h), k_n = n pi / L, so the left half's excess over the right
// is the sum of (-1)^((n-1)/2) cos(omega_n t) / n^3, whose first zero (0.2245 s here; the first mode's quarter
// period is 0.2200 s) the tank must reach within 7% (measured +4.8%; the shallow tank, amplitude 0.4 of its
// depth, +3.7%).
TEST(Liquid, ATankSloshingWithoutBreakingKeepsItsVolumeAndItsPeriod) {
  const double L = 0.5;
  for (const double cells : {3.0, 12.0}) {
    SceneDef s;
    s.name = "slosh";
    s.fps = 48;
    s.frames = cells < 6 ? 72 : 24;
    s.fluid.size = Vec3d(L, L, L);
    s.fluid.resolution = 32;
    s.fluid.boundary.fill(BoundaryKind::Wall);
    s.fluid.boundary[int(Side::YMax)] = BoundaryKind::Open;
    const double dx = L / 32, h = cells * dx;
    LiquidDef& l = s.liquid.emplace();
    ShapeDef plane;
    plane.kind = ShapeKind::Plane;
    plane.center = Vec3d(0.5 * L, h, 0.5 * L);
    plane.axis = Vec3d(0.075, 1.0, 0.0).normalized();  // the surface 0.0187 m (1.2 cells) above h at x = 0
    l.shape = plane;
    Simulation sim(s);
    const GridShape& g = sim.world().require<FluidDomain>(sim.fluid()).shape;
    auto imbalance = [&] {  // liquid in the left half less the right half, m^3
      const Array3f& phi = sim.world().require<LiquidLevelSet>(sim.fluid()).phi;
      double d = 0;
      for (int k = 0; k < g.nz; ++k)
        for (int j = 0; j < g.ny; ++j)
          for (int i = 0; i < g.nx; ++i)
            d += (i < g.nx / 2 ? 1 : -1) * cellFraction(phi(i, j, k), 1.0 / g.dx);
      return d * g.dx * g.dx * g.dx;
    };
    const double v0 = liquidVolume(sim.world(), sim.fluid());
    double worst = 0, crossing = -1, lastT = 0, lastD = imbalance();
    while (sim.frame() < s.frames) {
      const FrameReport r = sim.stepFrame();
      worst = std::max(worst, std::abs((r.liquidVolume + r.sprayVolume) / v0 - 1));
      const double d = imbalance();
      if (crossing < 0 && lastD > 0 && d <= 0) crossing = lastT + (sim.time() - lastT) * lastD / (lastD - d);
      lastT = sim.time();
      lastD = d;
    }
    auto theory = [&](double t) {
      double sum = 0;
      for (int n = 1; n < 40; n += 2) {
        const double kn = n * std::numbers::pi / L;
        sum += ((n / 2) % 2 ? -1.0 : 1.0) * std::cos(std::sqrt(9.81 * kn * std::tanh(kn * h)) * t) / (double(n) * n * n);
      }
      return sum;
    };
    double exact = 0;
    while (theory(exact) > 0) exact += 1e-5;
    std::printf("sloshing tank %.0f cells deep, %.2f s: worst volume change %+.3f%%; left-right imbalance first "
                "crosses zero at %.4f s (linear theory %.4f s, %+.1f%%)\n",
                cells, sim.time(), 100 * worst, crossing, exact, 100 * (crossing / exact - 1));
    EXPECT_LT(worst, 0.005) << cells << " cells deep";
    if (cells > 6) {
      EXPECT_GT(crossing, 0) << "the deep tank never swung";
      EXPECT_NEAR(crossing, exact, 0.07 * exact);
    }
  }
}

TEST(Liquid, ASourceFillsAtItsInflowRateAndASinkDrains) {
  SceneDef s = streamScene();
  const SourceDef src = s.sources.at(0);
  Simulation sim(s);
  // The liquid crossing the face row `plane` cells above the floor downward, per substep after the
  // projection: -v times the face's liquid fraction clamp(1/2 - phi_face / dx, 0, 1), dx^2 dt.
  const GridShape g = s.fluid.shape();
  const int plane = 3;
  double arrived = 0;
  sim.schedule().setAfterSystem([&](World& w, const StepContext& ctx, const SystemDesc& d) {
    if (d.name != "projection") return;
    const Array3f& phi = w.require<LiquidLevelSet>(sim.fluid()).phi;
    const Array3f& v = w.require<MacVelocity>(sim.fluid()).v;
    for (int k = 0; k < g.nz; ++k)
      for (int i = 0; i < g.nx; ++i) {
        const double phiFace = 0.5 * (phi(i, plane, k) + phi(i, plane - 1, k));
        arrived += -v(i, plane, k) * std::clamp(0.5 - phiFace / g.dx, 0.0, 1.0) * g.dx * g.dx * ctx.dt;
      }
  });
  double v1 = 0;
  for (int f = 0; f < 24; ++f) v1 = sim.stepFrame().liquidVolume;
  const double expected = inflowVolume(src, sim.time());
  const double withSpray = v1 + sprayVolume(sim.world(), sim.fluid(), s.liquid->particlesPerCell);
  // The pool: the level set below the plane and the droplets there.
  const Array3f& phi = sim.world().require<LiquidLevelSet>(sim.fluid()).phi;
  double pool = 0;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < plane; ++j)
      for (int i = 0; i < g.nx; ++i) pool += std::clamp(0.5 - phi(i, j, k) / g.dx, 0.0, 1.0);
  pool *= g.dx * g.dx * g.dx;
  const RemovedParticles& spray = sim.world().require<SprayParticles>(sim.fluid()).set;
  std::size_t low = 0;
  for (std::size_t p = 0; p < spray.size(); ++p) low += spray.position[p].y() < plane * g.dx;
  pool += double(low) * g.dx * g.dx * g.dx / s.liquid->particlesPerCell;
  std::printf("stream: %.5f m^3 in the level set, %.5f with the spray after %.2f s, inflow area x speed x t = %.5f "
              "(%+.1f%%); %.5f m^3 crossed the plane %d cells above the floor, the pool below it holds %.5f (%.1f%%)\n",
              v1, withSpray, sim.time(), expected, 100 * (withSpray / expected - 1), arrived, plane, pool,
              100 * pool / arrived);
  // The jet is 1.4 cells in radius at the source and, falling 0.8 m, should narrow to 0.8 cells at the floor,
  // which the level set cannot (the reinitialization grows a thin jet as it narrows): it arrives at about
  // 1.06 times the inflow by the plane's measure over the first second (0.0120 of 0.0113 m^3, most of it in
  // the last half), and the source delivers more than its nominal inflow (the region's first fill, 0.0007
  // m^3, and what it refills): the level set plus spray end at +40% of the nominal (docs/VALIDATION.md;
  // issue 16's 2% is not met). Until 2026-12-25 the floor film lost what the jet over-delivered (its
  // advection blended the film's edge with the dry floor), and the total read -2.3%: the pool kept 45% of
  // what crossed the plane. With the film in flux form (engine/levelset/wall_film.h) it keeps 90%: the test
  // asserts what reaches the floor stays there, and that no net liquid is lost.
  EXPECT_GT(pool / arrived, 0.8);
  EXPECT_LT(pool / arrived, 1.05);
  EXPECT_GT(withSpray / expected, 0.95);

  SceneDef d = stillPool(false);
  d.frames = 24;
  SourceDef sink;
  sink.name = "drain";
  sink.kind = SourceKind::Sink;
  sink.shape.kind = ShapeKind::Sphere;
  sink.shape.center = Vec3d(0.5, 0.0, 0.5);
  sink.shape.radius = 0.25;
  d.sources.push_back(sink);
  Simulation drain(d);
  // The first substep starts from rest, so nothing flows into the sink during it: what it removes is the
  // liquid inside the sink's region, the half of the ball that lies in the tank (the pool covers it). On
  // the grid that is the volume of max(phi, -d_sink) less the pool's, d_sink the ball's distance at the
  // cell centres, by the liquid's own measure (cellFractionVolume); the grid's figure and the half ball's
  // differ by the grid's resolution of a ball 4 cells across.
  const double v0 = liquidVolume(drain.world(), drain.fluid());
  const GridShape gs = d.fluid.shape();
  Array3f carved = drain.world().require<LiquidLevelSet>(drain.fluid()).phi;
  for (int k = 0; k < gs.nz; ++k)
    for (int j = 0; j < gs.ny; ++j)
      for (int i = 0; i < gs.nx; ++i)
        carved(i, j, k) = std::max(carved(i, j, k), float(-signedDistance(sink.shape, gs.cellCenter(i, j, k))));
  const double onGrid = v0 - cellFractionVolume(gs, carved, Array3u8{}, 0);
  double afterFirst = -1;
  drain.onSubstep([&](const SubstepInfo& info) {
    if (info.frame == 1 && info.substep == 1) afterFirst = liquidVolume(drain.world(), drain.fluid());
    return true;
  });
  const double a = drain.stepFrame().liquidVolume;
  double b = a;
  for (int f = 1; f < 24; ++f) b = drain.stepFrame().liquidVolume;
  const double region = 2.0 / 3.0 * std::numbers::pi * std::pow(sink.shape.radius, 3);
  std::printf("sink: first substep removed %.5f m^3; the sink's region in the tank holds %.5f m^3 on the grid (ratio "
              "%.4f), %.5f m^3 as a half ball (ratio %.4f); %.5f m^3 left after 0.5 s of %.5f\n", v0 - afterFirst,
              onGrid, (v0 - afterFirst) / onGrid, region, (v0 - afterFirst) / region, b, v0);
  ASSERT_GE(afterFirst, 0);
  EXPECT_NEAR((v0 - afterFirst) / onGrid, 1.0, 0.01);
  EXPECT_NEAR((v0 - afterFirst) / region, 1.0, 0.1);
  EXPECT_LT(b, a) << "the sink keeps removing the liquid that flows into it";
}

// Zalesak's disk through the engine (the shipped validation scene, one full revolution): with particles
// the area changes by under 0.3% (measured -0.00%); the plain level set's (+0.96%) is printed beside it.
// The old bound, 1%, let a particle correction that did nothing pass.
TEST(Liquid, ZalesakSceneWithParticlesKeepsItsArea) {
  double change[2] = {0, 0};
  for (int particles = 0; particles < 2; ++particles) {
    SceneDef s = scene("zalesak");
    s.liquid->particles = particles == 1;
    Simulation sim(s);
    const double a0 = sim.stepFrame().liquidVolume;
    FrameReport rep;
    while (sim.frame() < s.frames) rep = sim.stepFrame();
    change[particles] = rep.liquidVolume / a0 - 1;
  }
  std::printf("Zalesak slab, 100 cells across, one revolution: area change plain level set %+.2f%%, particle level "
              "set %+.2f%%\n", 100 * change[0], 100 * change[1]);
  EXPECT_LT(std::abs(change[1]), 0.003);
  EXPECT_LT(std::abs(change[1]), 0.3 * std::abs(change[0]));
}

// In a prescribed flow every piece of the liquid moves with the flow, the spray too: droplets set on a
// circle of Zalesak's rotation ride it (RK3 through the MAC field, as the level set's particles do),
// where free flight would drop them g t^2 / 2 = 8.5 mm in the frame and fling them off tangentially.
TEST(Liquid, DropletsOfAPrescribedFlowRideTheFlowInsteadOfFalling) {
  SceneDef s = scene("zalesak");
  s.fluid.resolution = 50;
  Simulation sim(s);
  RemovedParticles& spray = sim.world().require<SprayParticles>(sim.fluid()).set;
  const Vec3d c(0.5, 0.5, 0.02);
  const double omega = s.liquid->velocity->angularVelocity, radius = 0.3;
  constexpr int kDroplets = 8;
  for (int n = 0; n < kDroplets; ++n) {
    // On the lower half of the circle, away from the disk above the centre, so none rejoins it.
    const double a = std::numbers::pi * (1.1 + 0.1 * n);
    spray.push(Vec3d(c.x() + radius * std::cos(a), c.y() + radius * std::sin(a), c.z()).cast<float>(),
               Vec3f::Zero(), float(0.1 * s.fluid.shape().dx));
  }
  sim.stepFrame();
  ASSERT_EQ(spray.size(), std::size_t(kDroplets));
  double worst = 0;
  for (int n = 0; n < kDroplets; ++n) {
    const double a = std::numbers::pi * (1.1 + 0.1 * n) + omega * sim.time();
    const Vec3d exact(c.x() + radius * std::cos(a), c.y() + radius * std::sin(a), c.z());
    worst = std::max(worst, (spray.position[n].cast<double>() - exact).norm());
    // Their velocity is the flow's at their position: omega x (x - c).
    const Vec3d r = spray.position[n].cast<double>() - c;
    EXPECT_NEAR((spray.velocity[n].cast<double>() - omega * Vec3d(-r.y(), r.x(), 0)).norm(), 0, 1e-3);
  }
  std::printf("droplets on a circle of the rotation after a frame: %.2e m from the exact path (free fall: %.2e)\n",
              worst, 0.5 * 9.81 * sim.time() * sim.time());
  EXPECT_LT(worst, 1e-4);
}

// Enright's deformation (Enright et al. 2002 section 5.4) at 100^3 through the engine: the shipped scene,
// 64 particles per band cell, the full period T = 3 s (the sphere is stretched into a sheet thinner than
// a cell and brought back). The droplets that leave the level set move with the prescribed flow, so the
// sphere's material is the level set plus the spray (issue 16's measure); the exact flow keeps every point
// of the surface at least 0.13 from the walls, and so must the droplets (with gravity they fell onto the
// floor and made liquid there, which the level-set figure counted). Measured: level set -2.03%, with the
// spray -1.37%; the level set alone is held to its measured figure with a margin, so a regression of the
// grid's part shows even when the spray makes it up.
TEST(Liquid, EnrightDeformationAt100KeepsTheSpheresVolumeWithin2Percent) {
  const SceneDef s = scene("enright");
  Simulation sim(s);
  const GridShape g = s.fluid.shape();
  const double v0 = liquidVolume(sim.world(), sim.fluid());
  double extreme = 0, nearestWall = 1;
  FrameReport rep;
  while (sim.frame() < s.frames) {
    rep = sim.stepFrame();
    extreme = std::max(extreme, std::abs(rep.liquidVolume / v0 - 1));
    for (const Vec3f& p : sim.world().require<SprayParticles>(sim.fluid()).set.position)
      for (int a = 0; a < 3; ++a)
        nearestWall = std::min({nearestWall, double(p[a]) - g.origin[a], g.origin[a] + g.size()[a] - double(p[a])});
  }
  const double spray = sprayVolume(sim.world(), sim.fluid(), s.liquid->particlesPerCell);
  const double withSpray = (rep.liquidVolume + spray) / v0 - 1;
  std::printf("Enright deformation 100^3, one period: level set %+.2f%% (largest on the way %.2f%%), with the spray "
              "%+.2f%%, %zu+%zu particles, %zu droplets, nearest to a wall %.3f\n",
              100 * (rep.liquidVolume / v0 - 1), 100 * extreme, 100 * withSpray, rep.negativeParticles,
              rep.positiveParticles, rep.removedParticles, nearestWall);
  EXPECT_NEAR(rep.time, 3.0, 1e-9);
  EXPECT_LT(std::abs(withSpray), 0.02);
  EXPECT_LT(std::abs(rep.liquidVolume / v0 - 1), 0.025);
  EXPECT_GT(nearestWall, 0.1);
}

TEST(Liquid, SameHashAtOneAndTwoThreadsAndAfterAResume) {
  SceneDef s = scene("dam_break");
  s.fluid.resolution = 16;
  s.frames = 6;
  // Saved at frame 3: the particle arrays have changed length by then.
  test::expectSameHashAtOneAndTwoThreadsAndAfterAResume(s, 3);
}

}  // namespace
}  // namespace mb
