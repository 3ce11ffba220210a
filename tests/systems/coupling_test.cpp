// Solids as moving boundaries of the fluid through the engine (paper section VIII; systems/coupling.cpp):
// a kinematic paddle moving through still air carries the faces next to it at its velocity and leaves
// the rest divergence free, a body lowered into a pool raises the level by its submerged volume over the
// pool's area, a falling rigid sphere drags the air, and coupled scenes are deterministic and resume.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <cstdio>

#include "components/fluid_domain.h"
#include "components/liquid.h"
#include "components/mac_velocity.h"
#include "components/smoke_density.h"
#include "components/solid_boundary.h"
#include "components/solid_mesh.h"
#include "components/solid_motion.h"
#include "engine/core/simulation.h"
#include "engine/scene/scene_json.h"
#include "tests/support/determinism.h"

namespace mb {
namespace {

ShapeDef box(const Vec3d& c, const Vec3d& size) {
  ShapeDef s;
  s.kind = ShapeKind::Box;
  s.center = c;
  s.halfExtents = 0.5 * size;
  return s;
}

// A closed 1 m tank open at the top, `resolution` cells, 2 s at 24 fps, water up to `level` (16 particles
// per cell).
SceneDef waterTank(const char* name, int resolution, double level) {
  SceneDef s;
  s.name = name;
  s.fps = 24;
  s.frames = 48;
  s.fluid.size = Vec3d(1, 1, 1);
  s.fluid.resolution = resolution;
  s.fluid.boundary.fill(BoundaryKind::Wall);
  s.fluid.boundary[int(Side::YMax)] = BoundaryKind::Open;
  LiquidDef& l = s.liquid.emplace();
  l.shape = box(Vec3d(0.5, level - 1.0, 0.5), Vec3d(2, 2, 2));
  l.particlesPerCell = 16;
  return s;
}

// A closed 1 m box of still air, 24 cells, and a 0.25 m paddle moving along +x at `speed`.
SceneDef paddleScene(double speed, CouplingKind coupling) {
  SceneDef s;
  s.name = "paddle";
  s.fps = 24;
  s.frames = 6;
  s.coupling = coupling;
  s.fluid.size = Vec3d(1, 1, 1);
  s.fluid.resolution = 24;
  s.fluid.boundary.fill(BoundaryKind::Wall);
  s.fluid.vorticity = 0;
  KinematicDef k;
  k.name = "paddle";
  k.shape = box(Vec3d(0.3, 0.5, 0.5), Vec3d(0.1, 0.4, 0.4));
  k.path = {{0.0, Vec3d::Zero()}, {1.0, Vec3d(speed, 0, 0)}};
  s.kinematics.push_back(k);
  return s;
}

TEST(Coupling, KinematicPaddleMovesTheAirAroundIt) {
  const double speed = 0.5;
  SceneDef s = paddleScene(speed, CouplingKind::OneWay);
  Simulation sim(s);
  FrameReport rep;
  for (int f = 0; f < 3; ++f) rep = sim.stepFrame();
  World& w = sim.world();
  const Entity fluid = w.owners<FluidDomain>().at(0);
  const SolidBoundary& sb = w.require<SolidBoundary>(fluid);
  const MacVelocity& vel = w.require<MacVelocity>(fluid);
  const GridShape& g = w.require<FluidDomain>(fluid).shape;
  // The paddle's cells: 0.1 x 0.4 x 0.4 m at 1/24 m is about 2.4 x 9.6 x 9.6 cells.
  std::printf("paddle: %zu covered cells, max |u| %.3f m/s, max div %.3g 1/s after %d iterations\n", sb.solidCells,
              rep.maxVelocity, rep.maxDivergence, rep.pressureIterations);
  EXPECT_GT(sb.solidCells, 150u);
  EXPECT_LT(sb.solidCells, 400u);
  // Every x-face with a covered cell on one side and fluid on the other moves at the paddle's speed.
  int faces = 0, wrong = 0;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 1; i < g.nx; ++i) {
        const bool l = sb.owner[std::size_t(i - 1) + std::size_t(g.nx) * (j + std::size_t(g.ny) * k)] != 0;
        const bool r = sb.owner[std::size_t(i) + std::size_t(g.nx) * (j + std::size_t(g.ny) * k)] != 0;
        if (l == r) continue;
        ++faces;
        if (std::abs(vel.u(i, j, k) - speed) > 1e-4) ++wrong;
      }
  EXPECT_GT(faces, 100);
  EXPECT_EQ(wrong, 0);
  // The rest is divergence free to the solver's tolerance: |div u| dx below 1e-4 of the paddle's speed.
  EXPECT_LT(rep.maxDivergence * g.dx, 1e-4 * speed);
  // The air ahead of the paddle is pushed along, and flows back around it.
  EXPECT_GT(rep.maxVelocity, 0.9 * speed);
  double ahead = 0;
  const int ia = int((0.3 + speed * rep.time + 0.05) / g.dx) + 2;
  for (int k = 9; k < 15; ++k)
    for (int j = 9; j < 15; ++j) ahead += vel.u(ia, j, k) / 36.0;
  std::printf("paddle: mean u two cells ahead %.3f m/s\n", ahead);
  EXPECT_GT(ahead, 0.2 * speed);

  // Without coupling the air never moves.
  Simulation none(paddleScene(speed, CouplingKind::None));
  for (int f = 0; f < 3; ++f) rep = none.stepFrame();
  EXPECT_EQ(rep.maxVelocity, 0.0);
}

TEST(Coupling, PaddleSceneIsDeterministicAndResumes) {
  SceneDef s = paddleScene(0.5, CouplingKind::OneWay);
  s.frames = 4;
  test::expectSameHashAtOneAndTwoThreadsAndAfterAResume(s, 2);
}

// Height of the liquid's surface in cell column (i, k): where phi crosses zero going up.
double surfaceHeight(const GridShape& g, const Array3f& phi, int i, int k) {
  for (int j = 0; j + 1 < g.ny; ++j) {
    const double a = phi(i, j, k), b = phi(i, j + 1, k);
    if (a < 0 && b >= 0) return g.origin.y() + g.dx * (j + 0.5 + a / (a - b));
  }
  return -1;
}

double meanLevel(Simulation& sim) {
  World& w = sim.world();
  const Entity fluid = w.owners<FluidDomain>().at(0);
  const GridShape& g = w.require<FluidDomain>(fluid).shape;
  const Array3f& phi = w.require<LiquidLevelSet>(fluid).phi;
  double sum = 0;
  int n = 0;
  // The four corners' 3 x 3 columns, far from the body.
  for (int ci : {1, g.nx - 4})
    for (int ck : {1, g.nz - 4})
      for (int di = 0; di < 3; ++di)
        for (int dk = 0; dk < 3; ++dk) {
          sum += surfaceHeight(g, phi, ci + di, ck + dk);
          ++n;
        }
  return sum / n;
}

TEST(Coupling, BodyLoweredIntoAPoolRaisesItsLevelByTheSubmergedVolume) {
  // A 1 m tank, 32 cells, water 15.8 cells deep; a kinematic block 10 x 20 x 10 cells (its faces on cell
  // faces once it rests) is lowered from above the water until its bottom is 4 cells above the floor,
  // its top still out of the water. The water it displaces, A_b (L - b), raises the level L over the
  // tank's area A: L = (V - A_b b) / (A - A_b), V the liquid's volume (h0 A at the start). The level is
  // checked against the volume the liquid has (the displacement), and the volume on its own (what the
  // level set keeps): the rise against h0 A alone mixes the two. Before the constant extension in moving
  // solids (2026-12-23) the rise against h0 A was -2.84%, within 3%, because two errors cancelled: the
  // liquid lost 0.78% (the surface continued through the block moved down with it, an air gap under the
  // block) and the level stood 8.86% above the displacement of what was left.
  const int n = 32;
  const double dx = 1.0 / n, side = 10 * dx, height = 20 * dx;
  const double h0 = (15.5 + 0.3) * dx;
  SceneDef s = waterTank("lowered_block", n, h0);
  s.frames = 96;
  s.fluid.advection = AdvectionKind::SemiLagrangian;
  const double restBottom = 4 * dx, startBottom = h0 + 2 * dx;
  KinematicDef k;
  k.name = "block";
  k.shape = box(Vec3d(0.5, restBottom + 0.5 * height, 0.5), Vec3d(side, height, side));
  // Lowered at 0.4 m/s from 2 cells above the surface, then held.
  const double drop = startBottom - restBottom, t1 = drop / 0.4;
  k.path = {{0.0, Vec3d(0, drop, 0)}, {t1, Vec3d::Zero()}};
  s.kinematics.push_back(k);
  Simulation sim(s);
  FrameReport rep = sim.stepFrame();
  const double level0 = meanLevel(sim);
  const double v0 = rep.liquidVolume;
  // The level is averaged over the last 2.5 s, after the block stops at 1.1 s: the corners slosh with a
  // period of about 0.75 s and an amplitude of a sixth of the rise, so a window of 1.25 s (1.7 periods)
  // biased the mean by up to 3% either way.
  double level = 0, volume = 0;
  int samples = 0;
  while (sim.frame() < s.frames) {
    rep = sim.stepFrame();
    if (sim.frame() > s.frames - 60) { level += meanLevel(sim); volume += rep.liquidVolume; ++samples; }
  }
  level /= samples;
  volume /= samples;
  const double A = 1.0, Ab = side * side;
  const double expected = (h0 * A - Ab * restBottom) / (A - Ab) - h0;
  const double displaced = (volume * h0 / v0 - Ab * restBottom) / (A - Ab) - h0;  // the same with the volume kept
  const double rise = level - level0;
  std::printf("lowered block: level %.4f -> %.4f m, rise %.5f m vs %.5f for the liquid it has (%+.2f%%) and %.5f for "
              "the liquid it started with (%+.2f%%); liquid volume %+.2f%%, max |u| %.3f\n",
              level0, level, rise, displaced, 100 * (rise / displaced - 1), expected, 100 * (rise / expected - 1),
              100 * (volume / v0 - 1), rep.maxVelocity);
  EXPECT_NEAR(rise / displaced, 1.0, 0.03);
  EXPECT_NEAR(volume / v0, 1.0, 0.01);
}

TEST(Coupling, FallingRigidSphereDragsTheAir) {
  SceneDef s;
  s.name = "falling_sphere";
  s.fps = 24;
  s.frames = 6;
  s.fluid.size = Vec3d(1, 2, 1);
  s.fluid.resolution = 16;
  s.fluid.vorticity = 0;
  SolidDef sd;
  sd.name = "ball";
  sd.shape.kind = ShapeKind::Sphere;
  sd.shape.center = Vec3d(0.5, 1.5, 0.5);
  sd.shape.radius = 0.15;
  sd.latticeSpacing = 0.1;
  sd.refinementLevels = 1;
  sd.dynamics.kind = SolidMotionKind::Rigid;
  s.solids.push_back(sd);
  Simulation sim(s);
  FrameReport rep;
  while (sim.frame() < s.frames) rep = sim.stepFrame();
  World& w = sim.world();
  const Entity fluid = w.owners<FluidDomain>().at(0);
  const SolidBoundary& sb = w.require<SolidBoundary>(fluid);
  // After 0.25 s of free fall the ball moves at g t = 2.45 m/s; the faces under it move with it.
  const double vball = 9.81 * rep.time;
  std::printf("falling sphere: %zu covered cells, air max |u| %.3f m/s (ball %.3f), div %.3g\n", sb.solidCells,
              rep.maxVelocity, vball, rep.maxDivergence);
  EXPECT_GT(sb.solidCells, 20u);
  EXPECT_NEAR(rep.maxVelocity, vball, 0.05 * vball);
  EXPECT_LT(rep.maxDivergence * w.require<FluidDomain>(fluid).shape.dx, 1e-4 * vball);
}

}  // namespace
}  // namespace mb

namespace mb {
namespace {

// A 1 m tank of still water 0.8 m deep, 24 cells, with a rigid ball of radius 0.15 m at its middle.
SceneDef ballInWater(double density, CouplingKind coupling) {
  SceneDef s = waterTank("ball_in_water", 24, 0.8);
  s.coupling = coupling;
  SolidDef sd;
  sd.name = "ball";
  sd.shape.kind = ShapeKind::Sphere;
  sd.shape.center = Vec3d(0.5, 0.4, 0.5);
  sd.shape.radius = 0.15;
  sd.latticeSpacing = 0.05;
  sd.refinementLevels = 1;
  sd.dynamics.kind = SolidMotionKind::Rigid;
  sd.dynamics.density = density;
  s.solids.push_back(sd);
  return s;
}

struct BodyState {
  Vec3d x, v;
};
BodyState rigidState(Simulation& sim, const char* name) {
  World& w = sim.world();
  for (const Entity e : w.owners<SolidMotion>())
    if (w.name(e) == name) {
      const auto& r = w.require<SolidMotion>(e).rigid;
      return {Vec3d(r[0], r[1], r[2]), Vec3d(r[7], r[8], r[9])};
    }
  throw std::runtime_error("no rigid body named " + std::string(name));
}

// Largest speed of the ball over the scene's frames.
double maxBallSpeed(const SceneDef& s) {
  Simulation sim(s);
  double vmax = 0;
  while (sim.frame() < s.frames) {
    sim.stepFrame();
    vmax = std::max(vmax, rigidState(sim, "ball").v.norm());
  }
  return vmax;
}

TEST(TwoWayCoupling, NeutrallyBuoyantBallStaysAtRest) {
  // 2 s; the paper's improved u_old against the effective velocity alone (Guendelman et al. 2005).
  SceneDef s = ballInWater(1000, CouplingKind::TwoWay);
  const double scale = std::sqrt(9.81 * 1.0);
  const double improved = maxBallSpeed(s);
  s.couplingPredictVelocity = false;
  const double effective = maxBallSpeed(s);
  // The same ball solved rigid in the coupling solve (coupling_rigid_solve "rigid").
  s.couplingPredictVelocity = true;
  s.couplingRigidVariational = true;
  const double rigid = maxBallSpeed(s);
  std::printf("neutral ball over 2 s: max speed %.3g m/s = %.3g sqrt(g L) (u_old predicted); %.3g m/s = %.3g sqrt(g L) "
              "(u_old the effective velocity alone); %.3g m/s = %.3g sqrt(g L) (predicted, solved rigid)\n",
              improved, improved / scale, effective, effective / scale, rigid, rigid / scale);
  EXPECT_LT(improved, 1e-3 * scale);
  // Solved rigid it drifts to 1.35e-3 sqrt(g L) (the 1e-3 is met by the paper's solve, not this
  // one): the fluid's own projection still sees the ball as whole cells, which the coupling solve does not.
  EXPECT_LT(rigid, 2e-3 * scale);
}

// The same ball made elastic (E = 2e5 Pa, a soft jelly, and 2e9 Pa, near rigid): it must stay at rest
// too. Its nodes take the coupling pressure as the acceleration -grad p / rho of their material
// (pressureAccelerations, engine/fluid/coupling.h). With the paper's surface integral spread through the
// embedding weights instead, the nodes of the cut elements (masses down to 5% of the mean) took kicks of
// tens of m/s in a substep and a submerged elastic torus came apart within its first substeps (2026-12-23).
TEST(TwoWayCoupling, NeutrallyBuoyantElasticBallStaysAtRest) {
  const double scale = std::sqrt(9.81 * 1.0);
  for (const double youngs : {2e5, 2e9}) {
    SceneDef s = ballInWater(1000, CouplingKind::TwoWay);
    s.frames = 24;
    SolidDynamicsDef& d = s.solids[0].dynamics;
    d.kind = SolidMotionKind::Deformable;
    d.youngsModulus = youngs;
    d.poissonRatio = 0.3;
    Simulation sim(s);
    double vmax = 0, volumeChange = 0;
    const double v0 = sim.world().all<SolidMesh>().at(0).volume;
    while (sim.frame() < s.frames) {
      sim.stepFrame();
      for (const SolidMotion& m : sim.world().all<SolidMotion>())
        for (std::size_t i = 0; i + 2 < m.v.size(); i += 3)
          vmax = std::max(vmax, Vec3d(m.v[i], m.v[i + 1], m.v[i + 2]).norm());
      volumeChange = std::max(volumeChange, std::abs(sim.world().all<SolidMesh>().at(0).volume / v0 - 1));
    }
    std::printf("neutral elastic ball (E %.0e Pa) over 1 s: max node speed %.3g m/s = %.3g sqrt(g L); volume within %.2g\n",
                youngs, vmax, vmax / scale, volumeChange);
    EXPECT_LT(vmax, 1e-3 * scale);
    EXPECT_LT(volumeChange, 1e-3);
  }
}

// A flat rigid box (0.4 x 0.16 x 0.4 m) released at rest at its Archimedes draft in a 1 m tank of water
// 0.5 m deep, 32 cells. Returns the draft (surface level at the tank's corners less the box's bottom),
// averaged over the last second of 2 s.
double floatingDraft(double density, int resolution, double* sway = nullptr, bool rigidSolve = false) {
  const double height = 0.16, draft0 = height * density / 1000.0;
  const double h0 = 0.5;
  SceneDef s = waterTank("floating_box", resolution, h0);
  s.couplingRigidVariational = rigidSolve;
  SolidDef sd;
  sd.name = "ball";
  sd.shape = box(Vec3d(0.5, h0 - draft0 + 0.5 * height, 0.5), Vec3d(0.4, height, 0.4));
  sd.latticeSpacing = 0.04;
  sd.refinementLevels = 1;
  sd.dynamics.kind = SolidMotionKind::Rigid;
  sd.dynamics.density = density;
  s.solids.push_back(sd);
  Simulation sim(s);
  double draft = 0, lo = 1e9, hi = -1e9;
  int n = 0;
  while (sim.frame() < s.frames) {
    const FrameReport rep = sim.stepFrame();
    if (sim.frame() == 1) std::printf("box: embedded volume %.5f m^3 (box %.5f)\n", rep.solids.at(0).volume, 0.4 * height * 0.4);
    if (sim.frame() > s.frames - 24) {
      const double d = meanLevel(sim) - (rigidState(sim, "ball").x.y() - 0.5 * height);
      draft += d;
      lo = std::min(lo, d);
      hi = std::max(hi, d);
      ++n;
    }
  }
  if (sway) *sway = hi - lo;
  return draft / n;
}

TEST(TwoWayCoupling, FloatingBoxesFloatAtTheirArchimedesDraftWhenSolvedRigid) {
  // The box solved rigid in the coupling solve (coupling_rigid_solve "rigid", Batty, Bertails, Bridson
  // 2007): measured at 24 / 32 / 48 cells, density 500: -2.41% / -0.69% / -0.97% with the level set as
  // the solid's shape has it, and +0.07% at 32 cells once the faces share the embedded surface's volume;
  // 600: -3.19% / -2.44% / -0.42%, then +0.22%. The paper's solve (a fluid of the body's density, the
  // default) is printed beside it: it lets the light body spread over the water, and the box settles
  // deeper, the more so on finer grids (density 500: +7.6% / +12.4% / +20.6% at 24 / 32 / 48 cells;
  // 600: +8.2% / +7.1% / +8.6%), bounded so it cannot get worse unseen.
  for (const double density : {500.0, 600.0}) {
    const double expected = 0.16 * density / 1000.0;
    double sway = 0, swayFluid = 0;
    const double draft = floatingDraft(density, 32, &sway, true);
    const double fluid = floatingDraft(density, 32, &swayFluid, false);
    std::printf("32 cells, box of density %.0f: draft %.4f m vs %.4f (%+.2f%%) solved rigid, range over the last second %.4f m; "
                "%.4f m (%+.2f%%) solved as a fluid of its density\n",
                density, draft, expected, 100 * (draft / expected - 1), sway, fluid, 100 * (fluid / expected - 1));
    EXPECT_NEAR(draft / expected, 1.0, 0.02);
    EXPECT_LT(sway, 0.02 * expected);
    EXPECT_NEAR(fluid / expected, 1.0, 0.15);
  }
}

// Melting (issue 12): an ice cube (917 kg/m^3, 0.2 m) released at its Archimedes draft in a 1 m tank of water
// 0.5 m deep, 32 cells, melting at 2 cm/s on every face. Its draft fraction (the water level at the tank's
// corners less its lowest surface point, over its height) should stay the density ratio as it shrinks:
// Archimedes does not care about size. Measured over 0.5-1 s and 1.5-2 s (0.18 m and 0.14 m tall).
TEST(TwoWayCoupling, AMeltingIceCubeKeepsItsDraftFractionAsItShrinks) {
  const double side = 0.2, h0 = 0.5, ratio = 0.917;
  SceneDef s = waterTank("melting_ice", 32, h0);
  SolidDef sd;
  sd.name = "ice";
  sd.shape = box(Vec3d(0.5, h0 - ratio * side + 0.5 * side, 0.5), Vec3d::Constant(side));
  sd.latticeSpacing = 0.04;
  sd.refinementLevels = 1;
  sd.meltRate = 0.02;
  sd.dynamics.kind = SolidMotionKind::Rigid;
  sd.dynamics.density = 1000.0 * ratio;
  s.solids.push_back(sd);
  Simulation sim(s);
  const SolidMesh& sm = sim.world().require<SolidMesh>(sim.world().owners<SolidMesh>().at(0));
  double early = 0, late = 0, heightEarly = 0, heightLate = 0;
  int ne = 0, nl = 0;
  while (sim.frame() < s.frames) {
    sim.stepFrame();
    double lo = 1e9, hi = -1e9;
    for (const Vec3f& p : sm.surfaceWorld) {
      lo = std::min(lo, double(p.y()));
      hi = std::max(hi, double(p.y()));
    }
    const double fraction = (meanLevel(sim) - lo) / (hi - lo);
    if (sim.time() > 0.5 + 1e-9 && sim.time() <= 1.0 + 1e-9) { early += fraction; heightEarly += hi - lo; ++ne; }
    if (sim.time() > 1.5 + 1e-9) { late += fraction; heightLate += hi - lo; ++nl; }
  }
  early /= ne;
  late /= nl;
  std::printf("melting ice cube: draft fraction %.4f at %.3f m tall (0.5-1 s), %.4f at %.3f m (1.5-2 s); density ratio %.3f "
              "(%+.1f%%, %+.1f%%)\n", early, heightEarly / ne, late, heightLate / nl, ratio, 100 * (early / ratio - 1),
              100 * (late / ratio - 1));
  EXPECT_LT(heightLate / nl, heightEarly / ne - 0.03);  // it did shrink
  // Near neutral density the coupling solve's bias that sinks the light boxes above (+7 to +12%) is small.
  EXPECT_NEAR(early / ratio, 1.0, 0.02);
  EXPECT_NEAR(late / ratio, 1.0, 0.02);
  EXPECT_NEAR(late, early, 0.01);
}

// A 0.2 m cube of density 917 released at its draft, tilted by 5 degrees about z, in the 1 m tank of
// `n` cells: its largest tilt (degrees) over the second second, from its orientation every frame.
// Upright is stable at this density ratio (metacentric height 0.049 of the side), so the tilt should
// not grow.
double cubeTiltLastSecond(int n, bool rigidSolve) {
  const double side = 0.2, h0 = 0.5, ratio = 0.917;
  SceneDef s = waterTank("tilted_ice", n, h0);
  s.couplingRigidVariational = rigidSolve;
  SolidDef sd;
  sd.name = "ice";
  sd.shape = box(Vec3d(0.5, h0 - ratio * side + 0.5 * side, 0.5), Vec3d::Constant(side));
  sd.latticeSpacing = 0.04;
  sd.refinementLevels = 1;
  sd.dynamics.kind = SolidMotionKind::Rigid;
  sd.dynamics.density = 1000.0 * ratio;
  sd.dynamics.rotationAxis = Vec3d::UnitZ();
  sd.dynamics.rotationDegrees = 5.0;
  s.solids.push_back(sd);
  Simulation sim(s);
  double most = 0.0;
  while (sim.frame() < s.frames) {
    sim.stepFrame();
    if (sim.time() <= 1.0 + 1e-9) continue;
    const auto& r = sim.world().require<SolidMotion>(sim.world().owners<SolidMotion>().at(0)).rigid;
    const Vec3d up = Eigen::Quaterniond(r[3], r[4], r[5], r[6]).normalized() * Vec3d::UnitY();
    most = std::max(most, std::acos(std::clamp(up.y(), -1.0, 1.0)) * 180.0 / std::numbers::pi);
  }
  return most;
}

TEST(TwoWayCoupling, ATiltedFloatingCubeDoesNotTipOverWhenSolvedRigid) {
  // At 48 cells (a cube 9.6 cells across) the rigid solve's rocking decays; the paper's solve keeps it
  // (printed). At 32 cells neither decays (sampled every quarter second over 2 s: rigid 4.7 and 6.1
  // degrees at the peaks, the paper's 4.1 and 4.7), and a melting cube solved rigid starts to tumble
  // once it is 4-5 cells across (docs/VALIDATION.md): why coupling_rigid_solve "rigid" is not the default.
  const double rigid = cubeTiltLastSecond(48, true), fluid = cubeTiltLastSecond(48, false);
  std::printf("cube tilted by 5 degrees, 48 cells: largest tilt over the second second %.2f degrees solved rigid, %.2f solved "
              "as a fluid of its density\n", rigid, fluid);
  EXPECT_LT(rigid, 4.0);
}

// The ball's centre height after `seconds`, and its mean over the last second.
double ballHeightAfter(double density, double seconds, double* lastSecondMean = nullptr) {
  SceneDef s = ballInWater(density, CouplingKind::TwoWay);
  s.frames = int(seconds * s.fps);
  s.kinematics.push_back({"floor", box(Vec3d(0.5, -0.5, 0.5), Vec3d(2, 1, 2)), 0.5, {}});
  Simulation sim(s);
  double sum = 0;
  int n = 0;
  while (sim.frame() < s.frames) {
    sim.stepFrame();
    if (sim.frame() > s.frames - s.fps) { sum += rigidState(sim, "ball").x.y(); ++n; }
  }
  if (lastSecondMean) *lastSecondMean = sum / n;
  return rigidState(sim, "ball").x.y();
}

TEST(TwoWayCoupling, RisingBallAccelerationShowsTheAddedMass) {
  SceneDef s = ballInWater(200, CouplingKind::TwoWay);
  s.frames = 2;
  Simulation sim(s);
  while (sim.frame() < s.frames) sim.stepFrame();
  const double a = rigidState(sim, "ball").v.y() / sim.time();
  const double bare = 9.81 * 800 / 200, sphere = 9.81 * 800 / (200 + 500);
  std::printf("ball of density 200 rising: a = %.3f m/s^2; without added mass %.3f, with a sphere's (half the displaced "
              "water, unbounded) %.3f: added-mass coefficient %.2f\n",
              a, bare, sphere, (9.81 * 800 / a - 200) / 1000);
  EXPECT_NEAR(a / sphere, 1.0, 0.25);
}

// A ball of density 700 released at rest 5 mm above the floor rises as fast as the same ball released in
// mid-water (over its first 2 frames; the wall adds a little to its added mass). The coupling's pressure on
// the ball's underside used to be read as air there: the sampler took the solve's level set, 0 in the
// body's cells, and every point whose stencil was all body cells (the underside, between the lowest cell
// centres and the floor) felt no pressure. The floor ball then sank onto the floor (-7 mm against +11 mm in
// mid-water), and ball_pool.json's ball, once it had crashed to the floor, stayed there.
TEST(TwoWayCoupling, ABallOnTheFloorRisesAsFastAsOneInMidWater) {
  auto rise = [](double y0) {
    SceneDef s = ballInWater(700, CouplingKind::TwoWay);
    s.fluid.resolution = 32;
    s.frames = 2;
    s.solids[0].shape.center.y() = y0;
    Simulation sim(s);
    while (sim.frame() < s.frames) sim.stepFrame();
    return rigidState(sim, "ball").x.y() - y0;
  };
  const double floor = rise(0.155), middle = rise(0.4);
  std::printf("ball of density 700 over 1/12 s: rises %.4f m from the floor, %.4f m from mid-water (ratio %.2f)\n", floor,
              middle, floor / middle);
  EXPECT_GT(middle, 0.0);
  EXPECT_NEAR(floor / middle, 1.0, 0.3);
}

// Issue 11: a ball splashing into a pool keeps the pool's volume within 1% over 2 s without volume control.
// ball_pool.json as shipped (a rigid ball of density 700 thrown down at 2 m/s into water half the 1 m tank
// deep, two-way, 32 particles per cell, an open top) at 32 cells instead of 48 to keep the test short.
// The liquid is counted outside the ball's cells, so the volume the ball displaces is not counted as
// lost or gained. The splash is real: the ball reaches the floor and throws droplets (spray), and comes
// back up.
TEST(TwoWayCoupling, ABallSplashingIntoAPoolKeepsThePoolsVolume) {
  SceneDef s = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/ball_pool.json");
  ASSERT_EQ(s.coupling, CouplingKind::TwoWay);
  ASSERT_FALSE(s.liquid->volumeControl.enabled);
  s.fluid.resolution = 32;
  Simulation sim(s);
  double v0 = -1, worst = 0, worstLevelSet = 0, sprayMax = 0, lowest = 1e9, highestAfter = -1e9;
  double lowestTime = 0;
  while (sim.frame() < s.frames) {
    const FrameReport rep = sim.stepFrame();
    if (v0 < 0) v0 = rep.liquidVolume + rep.sprayVolume;  // after the first frame, as the dam break's tests
    worst = std::max(worst, std::abs((rep.liquidVolume + rep.sprayVolume) / v0 - 1));
    worstLevelSet = std::max(worstLevelSet, std::abs(rep.liquidVolume / v0 - 1));
    sprayMax = std::max(sprayMax, rep.sprayVolume);
    const double y = rigidState(sim, "ball").x.y();
    if (y < lowest) { lowest = y; lowestTime = sim.time(); }
    if (sim.time() > lowestTime + 0.2) highestAfter = std::max(highestAfter, y);
  }
  std::printf("ball splash, 32^3, 2 s: level set + spray worst %.3f%%, level set alone worst %.3f%%, spray at most "
              "%.2e m^3; ball centre lowest %.3f m at %.2f s, highest after %.3f m\n",
              100 * worst, 100 * worstLevelSet, sprayMax, lowest, lowestTime, highestAfter);
  EXPECT_LT(worst, 0.01);
  EXPECT_GT(sprayMax, 1e-4);       // it splashed: droplets of at least a few cells' volume left the surface
  EXPECT_LT(lowest, 0.1 + 0.05);   // radius 0.1: it reached (within half a radius of) the floor
  EXPECT_GT(highestAfter, 0.4);    // and came back up to float (Archimedes: centre about 0.46 m)
}

struct Bobbing {
  double top, mean, lo, hi;
};
Bobbing lightBallUnderWater(bool rigidSolve) {
  SceneDef s = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/ball_pool.json");
  s.fluid.resolution = 32;
  s.frames = 72;
  s.couplingRigidVariational = rigidSolve;
  s.solids[0].shape.center = Vec3d(0.5, 0.3, 0.5);
  s.solids[0].dynamics.density = 200;
  s.solids[0].dynamics.velocity = Vec3d::Zero();
  Simulation sim(s);
  Bobbing b{-1e9, 0, 1e9, -1e9};
  int n = 0;
  while (sim.frame() < s.frames) {
    sim.stepFrame();
    const double y = rigidState(sim, "ball").x.y();
    b.top = std::max(b.top, y);
    if (sim.frame() > s.frames - 24) { b.mean += y; ++n; b.lo = std::min(b.lo, y); b.hi = std::max(b.hi, y); }
  }
  b.mean /= n;
  return b;
}

// Issue 11: a ball of density 200 rises and floats. ball_pool.json's pool (water 0.5 m deep in the closed
// 1 m tank, open top) at 32 cells, its ball (radius 0.1 m) made of density 200 and released at rest under
// water, its centre at 0.3 m. Archimedes: a fifth of the sphere's volume below the surface puts its centre
// 0.0426 m above the level (the level rises 0.4 mm as it goes under). It jumps clear of the water (centre
// 0.73 m), falls back and bobs; the bobbing decays for a second (crests 0.73, 0.62, 0.54 m) and then
// rides the tank's slosh, about 2.5 cm either way. The mean over the last second: the paper's solve (the
// ball a fluid of its density in the coupling solve) floats 1.7 cm low, as its boxes float deep (+7-13%
// of their draft, FloatingBoxes above); solved rigid it floats at its draft.
TEST(TwoWayCoupling, ALightBallReleasedUnderWaterRisesAndFloatsAtItsDraft) {
  const double archimedes = 0.5 + 0.0426;
  const Bobbing paper = lightBallUnderWater(false), rigid = lightBallUnderWater(true);
  std::printf("light ball: paper's solve highest %.3f m, over the last second centre %.4f m (range %.4f-%.4f); solved "
              "rigid highest %.3f, centre %.4f (%.4f-%.4f); Archimedes %.4f\n",
              paper.top, paper.mean, paper.lo, paper.hi, rigid.top, rigid.mean, rigid.lo, rigid.hi, archimedes);
  for (const Bobbing& b : {paper, rigid}) {
    EXPECT_GT(b.top, 0.5);           // it reached the surface
    EXPECT_GT(b.lo, 0.5 - 0.1);      // and floats: never again fully under water
    EXPECT_LT(b.hi - b.lo, 0.08);    // bobbing within the slosh's few centimetres
  }
  EXPECT_NEAR(paper.mean, archimedes, 0.025);
  EXPECT_NEAR(rigid.mean, archimedes, 0.01);
}

TEST(TwoWayCoupling, HeavyBallSinksToTheFloorAndLightBallRisesToTheSurface) {
  // Radius 0.15 m, starting at 0.4 m in water 0.8 m deep. The light one reaches the surface after about
  // 0.25 s at 2.8 m/s and jumps out 0.5 m, as a real one would; it does not come to float: it re-enters at
  // 3 m/s and is thrown out as high again (open, issue 11: it loses no height to its splash; the force
  // coupling is explicit, and the ball is lighter than the water it drags along), so only the rise is
  // checked here. In ball_pool.json's deeper air space a lighter-loaded ball does come to float
  // (ALightBallReleasedUnderWaterRisesAndFloatsAtItsDraft).
  const double heavy = ballHeightAfter(2000, 1.5);
  const double light = ballHeightAfter(200, 0.25);
  std::printf("after 1.5 s a ball of density 2000 is at %.3f m (the floor at 0: at rest on it, 0.15); after 0.25 s one "
              "of 200 is at %.3f m (the surface at 0.8)\n",
              heavy, light);
  EXPECT_LT(heavy, 0.2);
  EXPECT_GT(light, 0.7);
}

// The paper's elastic torus (E 2e5 Pa, a soft rubber, density 500) dropped flat from 0.23 m into a pool
// 0.4 m deep, 32 cells, 2 s. It enters at 2.2 m/s, plunges to about a torus height below its floating
// level (energy: it is half as heavy as the water it displaces), comes back up past that level and bobs
// about it. Before 2026-12-23 it fell through the pool to the floor and crumpled there: the implicit step
// of the solids let a body keep any velocity pattern it started a step with (elastic forces at x0 alone,
// see stepFem), and the liquid's level set, extended linearly into the body, moved down with it, so the
// body met air under itself (the constant extension in moving solids, liquid_in_solids).
TEST(TwoWayCoupling, ElasticTorusDroppedIntoWaterFloatsAndBobs) {
  const double level = 0.4;
  SceneDef s = waterTank("torus_pool", 32, level);
  SolidDef sd;
  sd.name = "torus";
  sd.shape.kind = ShapeKind::Torus;
  sd.shape.center = Vec3d(0.5, 0.7, 0.5);
  sd.shape.axis = Vec3d(0, 1, 0);
  sd.shape.radius = 0.2;
  sd.shape.minorRadius = 0.07;
  sd.latticeSpacing = 0.04;
  sd.refinementLevels = 1;
  sd.dynamics.kind = SolidMotionKind::Deformable;
  sd.dynamics.density = 500;
  sd.dynamics.youngsModulus = 2e5;
  sd.dynamics.stiffnessDamping = 2e-4;
  s.solids.push_back(sd);
  Simulation sim(s);
  World& w = sim.world();
  const SolidMesh& sm = w.all<SolidMesh>().at(0);
  const SolidMotion& m = w.all<SolidMotion>().at(0);
  const double v0 = sm.volume;
  double pool0 = -1, pool = -1, lowestSurface = 1e9, fastest = 0, volumeChange = 0, lastSecond = 0, prev = 0, prevRate = 0;
  int turns = 0, n = 0;
  while (sim.frame() < s.frames) {
    pool = sim.stepFrame().liquidVolume;
    if (pool0 < 0) pool0 = pool;  // in the air for its first frames: the pool as it starts
    double y = 0;
    for (std::size_t i = 1; i < m.x.size(); i += 3) y += m.x[i];
    y /= double(m.x.size() / 3);
    for (std::size_t i = 0; i + 2 < m.v.size(); i += 3) fastest = std::max(fastest, Vec3d(m.v[i], m.v[i + 1], m.v[i + 2]).norm());
    for (const Vec3f& p : sm.surfaceWorld) lowestSurface = std::min(lowestSurface, double(p.y()));
    volumeChange = std::max(volumeChange, std::abs(sm.volume / v0 - 1));
    const double rate = y - prev;
    if (sim.frame() > 2 && rate * prevRate < 0) ++turns;  // the centre stopped and turned back
    if (sim.frame() > s.frames - s.fps) { lastSecond += y; ++n; }
    prev = y;
    prevRate = rate;
  }
  lastSecond /= n;
  std::printf("elastic torus into water: lowest surface point %.3f m (floor 0), %d turns of its centre, centre over the "
              "last second %.3f m (Archimedes %.3f), fastest node %.2f m/s, volume within %.2g, pool volume %+.2f%%\n",
              lowestSurface, turns, lastSecond, level, fastest, volumeChange, 100 * (pool / pool0 - 1));
  EXPECT_GT(lowestSurface, 0.03);        // stopped by the water, not the floor
  EXPECT_GE(turns, 3);                   // down, up, down, up: it bobs
  EXPECT_NEAR(lastSecond, level, 0.04);  // about its floating level
  EXPECT_LT(fastest, 4.0);               // entered at 2.2 m/s; no node flies off
  EXPECT_LT(volumeChange, 0.01);
  // The pool's loss is the liquid's (issue 16), and it depends on the trajectory, not on the solve's
  // accuracy: the MGPCG boundary band with 0 / 2 / 4 / 8 sweeps and radius 2, and 4 sweeps at radius 1, all to
  // the same 1e-6, gave -0.96 / -1.09 / -1.59 / -1.00 / -1.33%. The bound sits above that spread.
  EXPECT_NEAR(pool / pool0, 1.0, 0.02);
}

TEST(TwoWayCoupling, CoupledSceneIsDeterministicAndResumes) {
  SceneDef s = ballInWater(600, CouplingKind::TwoWay);
  s.frames = 4;
  test::expectSameHashAtOneAndTwoThreadsAndAfterAResume(s, 2);
  s.couplingRigidVariational = true;  // and with the ball solved rigid
  test::expectSameHashAtOneAndTwoThreadsAndAfterAResume(s, 2);
}


// A closed 1 m box of air, 24 cells, with hot smoke rising from a source near the floor under a sheet
// that spans the whole box at y = 0.6 (open above it).
SceneDef smokeUnderSheet(CouplingKind coupling) {
  SceneDef s;
  s.name = "sheet_over_smoke";
  s.fps = 24;
  s.frames = 48;
  s.coupling = coupling;
  s.fluid.size = Vec3d(1, 1, 1);
  s.fluid.resolution = 24;
  SourceDef src;
  src.name = "burner";
  src.kind = SourceKind::Smoke;
  src.shape.kind = ShapeKind::Sphere;
  src.shape.center = Vec3d(0.5, 0.15, 0.5);
  src.shape.radius = 0.1;
  src.rate = 2.0;
  src.temperature = 500;
  s.sources.push_back(src);
  ShellDef sh;
  sh.name = "sheet";
  sh.width = sh.height = 1.4;
  sh.center = Vec3d(0.5, 0.6, 0.5);
  sh.uAxis = Vec3d::UnitX();
  sh.vAxis = Vec3d::UnitZ();
  sh.latticeSpacing = 0.1;
  sh.refinementLevels = 0;
  s.shells.push_back(sh);
  return s;
}

// Smoke (kg/m^3 times m^3) above and below y = 0.6.
std::pair<double, double> smokeAboveAndBelow(Simulation& sim) {
  World& w = sim.world();
  const Entity fluid = w.owners<FluidDomain>().at(0);
  const GridShape& g = w.require<FluidDomain>(fluid).shape;
  const Array3f& d = w.require<SmokeDensity>(fluid).value;
  double above = 0, below = 0;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) (g.cellCenter(i, j, k).y() > 0.6 ? above : below) += d(i, j, k);
  return {above, below};
}

// The sheet closes every face it crosses, so no velocity carries smoke through it, and the advection does
// not interpolate across it (visibility, advectCellScalarsVisible): without that pass 5% of the smoke was
// above it after 2 s; with the sheet passed through (coupling none), 94%.
TEST(Coupling, ClosedSheetKeepsTheSmokeBelowIt) {
  Simulation sim(smokeUnderSheet(CouplingKind::OneWay));
  FrameReport rep;
  while (sim.frame() < 48) rep = sim.stepFrame();
  const auto [above, below] = smokeAboveAndBelow(sim);
  const SolidBoundary& sb = sim.world().require<SolidBoundary>(sim.world().owners<FluidDomain>().at(0));
  Simulation none(smokeUnderSheet(CouplingKind::None));
  while (none.frame() < 48) none.stepFrame();
  const auto [aboveNone, belowNone] = smokeAboveAndBelow(none);
  std::printf("sheet over smoke after 2 s: %zu closed faces; smoke above / below %.3g (without the sheet as a boundary "
              "%.3g); max div %.3g 1/s\n",
              sb.closedFaces, above / below, aboveNone / belowNone, rep.maxDivergence);
  EXPECT_EQ(sb.closedFaces, 24u * 24u);
  EXPECT_LT(above, 1e-3 * below);
  EXPECT_GT(aboveNone, 0.5 * belowNone);
}


// A free square sheet of paper (0.1 kg/m^2, 0.5 m across, no pins) released at rest at y = 0.75 in a 1 m
// box of still air (open top), n cells, spanned by u = x and `vAxis`, on a lattice of `spacing`.
SceneDef fallingSheet(CouplingKind coupling, int n, const Vec3d& vAxis, double spacing) {
  SceneDef s;
  s.name = "falling_sheet";
  s.fps = 24;
  s.frames = 6;
  s.coupling = coupling;
  s.fluid.size = Vec3d(1, 1, 1);
  s.fluid.resolution = n;
  s.fluid.vorticity = 0;
  s.fluid.boundary.fill(BoundaryKind::Wall);
  s.fluid.boundary[int(Side::YMax)] = BoundaryKind::Open;
  ShellDef sh;
  sh.name = "sheet";
  sh.width = sh.height = 0.5;
  sh.center = Vec3d(0.5, 0.75, 0.5);
  sh.uAxis = Vec3d::UnitX();
  sh.vAxis = vAxis;
  sh.latticeSpacing = spacing;
  sh.refinementLevels = 0;
  sh.cloth.emplace().density = 0.1;
  s.shells.push_back(sh);
  return s;
}

// The flat sheet at 32 cells: the mean vertical velocity of its nodes after 0.25 s.
double fallingSheetVelocity(CouplingKind coupling) {
  SceneDef s = fallingSheet(coupling, 32, Vec3d::UnitZ(), 0.05);
  Simulation sim(s);
  while (sim.frame() < s.frames) sim.stepFrame();
  const ShellMotion& m = sim.world().require<ShellMotion>(sim.world().owners<ShellMotion>().at(0));
  double vy = 0;
  for (std::size_t i = 0; i < m.v.size() / 3; ++i) vy += m.v[3 * i + 1];
  return vy / double(m.v.size() / 3);
}

TEST(TwoWayCoupling, AFallingSheetIsHeldUpByTheAir) {
  // Two-way, the air's pressure under the sheet (its nodes' velocities in the coupling solve) holds it up:
  // a sheet this light reaches about its terminal speed, sqrt(2 m g / (rho C_d A)) ~ 1.2 m/s for C_d ~ 1.2,
  // within the first tenth of a second. One way (the sheet a moving boundary the air cannot push) it falls
  // freely, -g t = -2.45 m/s.
  const double twoWay = fallingSheetVelocity(CouplingKind::TwoWay), oneWay = fallingSheetVelocity(CouplingKind::OneWay);
  std::printf("falling sheet after 0.25 s: mean velocity %.3f m/s two-way, %.3f m/s one-way (free fall %.3f)\n", twoWay,
              oneWay, -9.81 * 0.25);
  EXPECT_NEAR(oneWay, -9.81 * 0.25, 0.05 * 9.81 * 0.25);
  EXPECT_LT(twoWay, -0.2);                // it falls
  EXPECT_GT(twoWay, -0.5 * 9.81 * 0.25);  // but at most half as fast as freely
}

TEST(TwoWayCoupling, AFallingSheetIsDeterministicAndResumes) {
  // Tilted, so it slides and turns as it falls; cloth is two-way by default.
  SceneDef s = fallingSheet(CouplingKind::Auto, 16, Vec3d(0, 0.2, 1).normalized(), 0.1);
  s.frames = 4;
  ASSERT_EQ(resolvedCoupling(s), CouplingKind::TwoWay);
  test::expectSameHashAtOneAndTwoThreadsAndAfterAResume(s, 2);
}

TEST(TwoWayCoupling, LightBallInASmokeJetAcceleratesAlongIt) {
  // No gravity; a light rigid ball (density 5, air 1) over a source that sets the air in it moving up at
  // 2 m/s: the jet's pressure pushes the ball up, the air around it not sideways.
  SceneDef s;
  s.name = "ball_in_jet";
  s.fps = 24;
  s.frames = 12;
  s.fluid.size = Vec3d(1, 1, 1);
  s.fluid.resolution = 24;
  s.fluid.gravity = Vec3d::Zero();
  s.fluid.vorticity = 0;
  SourceDef jet;
  jet.name = "jet";
  jet.kind = SourceKind::Smoke;
  jet.shape.kind = ShapeKind::Sphere;
  jet.shape.center = Vec3d(0.5, 0.15, 0.5);
  jet.shape.radius = 0.1;
  jet.velocity = Vec3d(0, 2.0, 0);
  s.sources.push_back(jet);
  SolidDef sd;
  sd.name = "ball";
  sd.shape.kind = ShapeKind::Sphere;
  sd.shape.center = Vec3d(0.5, 0.45, 0.5);
  sd.shape.radius = 0.1;
  sd.latticeSpacing = 0.05;
  sd.refinementLevels = 1;
  sd.dynamics.kind = SolidMotionKind::Rigid;
  sd.dynamics.density = 5;
  s.solids.push_back(sd);
  Simulation sim(s);
  while (sim.frame() < s.frames) sim.stepFrame();
  const BodyState b = rigidState(sim, "ball");
  std::printf("ball in a jet after 0.5 s: v = (%.3f, %.3f, %.3f) m/s, risen %.3f m\n", b.v.x(), b.v.y(), b.v.z(),
              b.x.y() - 0.45);
  EXPECT_GT(b.v.y(), 0.1);
  EXPECT_LT(std::abs(b.v.x()) + std::abs(b.v.z()), 0.2 * b.v.y());
  // Uncoupled (one way) it stays where it is.
  s.coupling = CouplingKind::OneWay;
  Simulation one(s);
  while (one.frame() < s.frames) one.stepFrame();
  EXPECT_EQ(rigidState(one, "ball").v.norm(), 0.0);
}

// The two-way coupling solve runs with fluid.pressure's iteration limit and tolerance, and is reported as
// the projection is when it stops at the limit (issue 17): counted in the frame, or an error naming
// coupling_pressure (it runs before the projection in the substep).
TEST(TwoWayCoupling, CouplingSolveStoppedAtMaxIterationsIsCountedOrStopsTheFrame) {
  SceneDef s;
  s.name = "falling_sphere";
  s.fps = 24;
  s.frames = 1;
  s.fluid.size = Vec3d(1, 2, 1);
  s.fluid.resolution = 16;
  s.fluid.vorticity = 0;
  s.fluid.pressureMaxIterations = 1;
  SolidDef sd;
  sd.name = "ball";
  sd.shape.kind = ShapeKind::Sphere;
  sd.shape.center = Vec3d(0.5, 1.5, 0.5);
  sd.shape.radius = 0.15;
  sd.latticeSpacing = 0.1;
  sd.refinementLevels = 1;
  sd.dynamics.kind = SolidMotionKind::Rigid;
  s.solids.push_back(sd);
  ASSERT_EQ(resolvedCoupling(s), CouplingKind::TwoWay);
  {
    Simulation sim(s);
    const FrameReport rep = sim.stepFrame();
    // The coupling solve's and the projection's, both stopped after one iteration in each substep.
    EXPECT_GT(rep.pressureUnconverged, rep.substeps);
    EXPECT_LE(rep.pressureUnconverged, 2 * rep.substeps);
  }
  s.fluid.pressureUnconverged = UnconvergedPolicy::Error;
  Simulation sim(s);
  try {
    sim.stepFrame();
    ADD_FAILURE() << "no SystemError";
  } catch (const SystemError& e) {
    EXPECT_EQ(e.system, "coupling_pressure") << e.what();
    EXPECT_EQ(e.frame, 1);
    EXPECT_NE(std::string(e.what()).find("the coupling pressure solve stopped at max_iterations 1"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace mb
