// Solids as moving boundaries of the fluid through the engine (paper section VIII; systems/coupling.cpp):
// a kinematic paddle moving through still air carries the faces next to it at its velocity and leaves
// the rest divergence free, a body lowered into a pool raises the level by its submerged volume over the
// pool's area, a falling rigid sphere drags the air, and coupled scenes are deterministic and resume.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "components/fluid_domain.h"
#include "components/liquid.h"
#include "components/mac_velocity.h"
#include "components/solid_boundary.h"
#include "engine/core/simulation.h"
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
  // tank's area A: L = (h0 A - A_b b) / (A - A_b).
  const int n = 32;
  const double dx = 1.0 / n, side = 10 * dx, height = 20 * dx;
  SceneDef s;
  s.name = "lowered_block";
  s.fps = 24;
  s.frames = 60;
  s.fluid.size = Vec3d(1, 1, 1);
  s.fluid.resolution = n;
  s.fluid.boundary.fill(BoundaryKind::Wall);
  s.fluid.boundary[int(Side::YMax)] = BoundaryKind::Open;
  s.fluid.advection = AdvectionKind::SemiLagrangian;
  const double h0 = (15.5 + 0.3) * dx;
  LiquidDef& l = s.liquid.emplace();
  l.shape = box(Vec3d(0.5, h0 - 1.0, 0.5), Vec3d(2, 2, 2));
  l.particlesPerCell = 16;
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
  // The level is averaged over the last 1.25 s, about one period of the tank's first sloshing mode.
  double level = 0;
  int samples = 0;
  while (sim.frame() < s.frames) {
    rep = sim.stepFrame();
    if (sim.frame() > s.frames - 30) { level += meanLevel(sim); ++samples; }
  }
  level /= samples;
  const double A = 1.0, Ab = side * side;
  const double expected = (h0 * A - Ab * restBottom) / (A - Ab) - h0;
  const double rise = level - level0;
  std::printf("lowered block: level %.4f -> %.4f m, rise %.5f m vs %.5f (%+.2f%%); liquid volume %+.2f%%, max |u| %.3f\n",
              level0, level, rise, expected, 100 * (rise / expected - 1), 100 * (rep.liquidVolume / v0 - 1),
              rep.maxVelocity);
  EXPECT_NEAR(rise / expected, 1.0, 0.03);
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
