// Checks of the corotated FEM with backward Euler (issue 5; Losasso et al. 2006 section V; Irving, Teran,
// Fedkiw 2004): the patch test (zero force at rest, the analytic stress under uniform stretch), energy that
// never grows in a free vibration, recovery of inverted elements, an elastic torus bouncing on the
// ground, CG against CHOLMOD, and bit-identical results at 1 and 2 threads.
#include "engine/dynamics/fem.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "engine/levelset/shape.h"
#include "engine/mesh/marching_tets.h"
#include "engine/mesh/tet_mesh.h"

namespace mb {
namespace {

// A box of nx*ny*nz cubes of edge h, each cut into the six Kuhn tetrahedra around its main diagonal
// (conforming across cubes), positively oriented.
struct GridMesh {
  std::vector<Vec3d> x;
  std::vector<std::array<int, 4>> tets;
};
GridMesh kuhnBox(int nx, int ny, int nz, double h) {
  GridMesh m;
  auto id = [&](int i, int j, int k) { return i + (nx + 1) * (j + (ny + 1) * k); };
  for (int k = 0; k <= nz; ++k)
    for (int j = 0; j <= ny; ++j)
      for (int i = 0; i <= nx; ++i) m.x.push_back(h * Vec3d(i, j, k));
  const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i)
        for (const auto& p : perms) {
          Vec3i c(i, j, k);
          std::array<int, 4> t;
          t[0] = id(c.x(), c.y(), c.z());
          for (int s = 0; s < 3; ++s) {
            c[p[s]] += 1;
            t[s + 1] = id(c.x(), c.y(), c.z());
          }
          if (tetSignedVolume(m.x[t[0]], m.x[t[1]], m.x[t[2]], m.x[t[3]]) < 0) std::swap(t[2], t[3]);
          m.tets.push_back(t);
        }
  return m;
}

double totalVolume(const FemBody& b) {
  double v = 0;
  for (const auto& t : b.tets) v += tetSignedVolume(b.x[t[0]], b.x[t[1]], b.x[t[2]], b.x[t[3]]);
  return v;
}

FemParams exactParams() {
  FemParams p;
  p.gravity.setZero();
  p.solver = FemLinearSolver::Cholmod;
  p.newtonIterations = 20;
  p.newtonTolerance = 1e-11;
  p.rotationIterations = 8;
  return p;
}

TEST(FemPatch, RestStateHasZeroForce) {
  const GridMesh g = kuhnBox(3, 3, 3, 0.1);
  FemBody b = makeFemBody(g.x, g.tets, FemMaterial{});
  // Rigidly rotate and translate the rest shape: still force free (corotated model is frame invariant).
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.7, Vec3d(1, 2, 3).normalized()).toRotationMatrix();
  for (auto& x : b.x) x = R * x + Vec3d(0.3, -1, 2);
  FemWorkspace ws;
  std::vector<Vec3d> f;
  const double e = computeElasticForces(b, f, ws, 20);
  const double scale = 1e5 * 0.1 * 0.1;  // E h^2, a typical nodal force
  double fmax = 0;
  for (const auto& v : f) fmax = std::max(fmax, v.norm());
  EXPECT_LT(fmax, 1e-9 * scale);
  EXPECT_LT(e, 1e-12);
}

TEST(FemPatch, UniformStretchGivesAnalyticStress) {
  const int n = 3;
  const double h = 0.1, L = n * h, s = 1.1;
  const GridMesh g = kuhnBox(n, n, n, h);
  FemMaterial mat;
  FemBody b = makeFemBody(g.x, g.tets, mat);
  for (auto& x : b.x) x.x() *= s;
  FemWorkspace ws;
  std::vector<Vec3d> f;
  computeElasticForces(b, f, ws, 20);
  const double mu = lameMu(mat.youngsModulus, mat.poissonRatio);
  const double la = lameLambda(mat.youngsModulus, mat.poissonRatio);
  // F = diag(s, 1, 1), R = I: P = 2 mu (F - I) + lambda tr(F - I) I.
  const double P11 = 2 * mu * (s - 1) + la * (s - 1), P22 = la * (s - 1);
  const double scale = P11 * h * h;
  Vec3d faceX = Vec3d::Zero(), faceY = Vec3d::Zero();
  for (std::size_t i = 0; i < b.x.size(); ++i) {
    const Vec3d& X = b.restX[i];
    const bool bx = X.x() < 1e-9 || X.x() > L - 1e-9, by = X.y() < 1e-9 || X.y() > L - 1e-9,
               bz = X.z() < 1e-9 || X.z() > L - 1e-9;
    if (!bx && !by && !bz) {
      EXPECT_LT(f[i].norm(), 1e-9 * scale) << "interior node " << i;
    }
    if (X.x() > L - 1e-9) faceX += f[i];
    if (X.y() > L - 1e-9) faceY += f[i];
  }
  // The elastic force on a face is minus the traction P N A (A = L^2 in material space).
  EXPECT_NEAR(faceX.x(), -P11 * L * L, 1e-9 * P11 * L * L);
  EXPECT_NEAR(faceY.y(), -P22 * L * L, 1e-9 * P11 * L * L);
  EXPECT_NEAR(faceX.y(), 0.0, 1e-9 * P11 * L * L);
}

TEST(FemEnergy, FreeVibrationNeverGainsEnergy) {
  const GridMesh g = kuhnBox(4, 1, 1, 0.05);
  FemMaterial mat;
  mat.youngsModulus = 1e4;
  FemBody b = makeFemBody(g.x, g.tets, mat);
  for (auto& x : b.x) x.x() *= 1.2;  // stretched bar released
  FemWorkspace ws;
  const FemParams p = exactParams();
  double e = femKineticEnergy(b) + femElasticEnergy(b);
  const double e0 = e;
  double maxKinetic = 0;
  for (int step = 0; step < 150; ++step) {
    stepFem(b, p, {}, 1.0 / 240, ws);
    const double k = femKineticEnergy(b);
    const double en = k + femElasticEnergy(b);
    maxKinetic = std::max(maxKinetic, k);
    ASSERT_LE(en, e * (1 + 1e-9) + 1e-14 * e0) << "step " << step;
    e = en;
  }
  std::printf("bar: initial energy %.4e J, max kinetic %.4e J, final %.4e J\n", e0, maxKinetic, e);
  EXPECT_GT(maxKinetic, 0.05 * e0);  // it did vibrate, not just creep back
  EXPECT_LT(e, e0);
}

// One linearised step, as the engine takes it away from contact (a single Newton iteration), of a stiff
// block (E 2e7 Pa, density 500) at rest shape moving with a uniform compression (0.5 m/s at its faces)
// at a frame-sized step: backward Euler resists the velocity it starts with, so the block ends the step
// barely strained, and no energy appears. With the elastic forces taken at x0 for the first iterate, the
// step dropped Baraff and Witkin's h^2 K v0 term: the block kept its velocity, its volume went to 40% of
// rest in the one step and its energy from 0.036 J to 2600 J (2026-12-23; an elastic torus hitting water
// at 2 m/s came apart that way).
TEST(FemEnergy, OneLinearisedStepResistsTheVelocityItStartsWith) {
  const double h = 0.02;
  const GridMesh g = kuhnBox(4, 4, 4, h);
  FemMaterial mat;
  mat.youngsModulus = 2e7;
  mat.density = 500;
  FemBody b = makeFemBody(g.x, g.tets, mat);
  const Vec3d centre = Vec3d::Constant(2 * h);
  for (std::size_t i = 0; i < b.x.size(); ++i) b.v[i] = -0.5 / (2 * h) * (b.x[i] - centre);
  FemParams p;
  p.gravity.setZero();
  p.newtonIterations = 3;
  p.linearWithoutContact = true;
  FemWorkspace ws;
  const double v0 = totalVolume(b), e0 = femKineticEnergy(b);
  const FemStepStats st = stepFem(b, p, {}, 1.0 / 48, ws);
  const double e1 = femKineticEnergy(b) + femElasticEnergy(b);
  std::printf("stiff block compressed at 0.5 m/s, one step of 1/48 s: volume %.4f of rest, energy %.3e J -> %.3e J "
              "(%d Newton iteration)\n",
              totalVolume(b) / v0, e0, e1, st.newtonIterations);
  EXPECT_EQ(st.newtonIterations, 1);
  EXPECT_NEAR(totalVolume(b) / v0, 1.0, 0.01);
  EXPECT_LE(e1, e0);
}

TEST(FemInversion, InvertedTetRecovers) {
  std::vector<Vec3d> X = {Vec3d(0, 0, 0), Vec3d(0.1, 0, 0), Vec3d(0, 0.1, 0), Vec3d(0, 0, 0.1)};
  FemMaterial mat;
  mat.massDamping = 2.0;
  FemBody b = makeFemBody(X, {{0, 1, 2, 3}}, mat);
  b.x[3] = Vec3d(0.02, 0.02, -0.05);  // node 3 pushed through the opposite face
  const double V0 = b.restVolume[0];
  ASSERT_LT(totalVolume(b), 0.0);
  FemWorkspace ws;
  for (int step = 0; step < 240; ++step) stepFem(b, exactParams(), {}, 1.0 / 240, ws);
  EXPECT_NEAR(totalVolume(b), V0, 0.02 * V0);
  // The rest shape up to a rotation: edge lengths back.
  for (int a = 0; a < 4; ++a)
    for (int c = a + 1; c < 4; ++c)
      EXPECT_NEAR((b.x[a] - b.x[c]).norm(), (X[a] - X[c]).norm(), 0.01 * 0.1);
}

TEST(FemInversion, FlippedBlockRecovers) {
  const GridMesh g = kuhnBox(3, 3, 3, 0.1);
  FemMaterial mat;
  mat.massDamping = 2.0;
  FemBody b = makeFemBody(g.x, g.tets, mat);
  for (auto& x : b.x) x.y() = -0.3 * x.y();  // every element inverted and squashed
  FemWorkspace ws;
  FemParams p = exactParams();
  p.newtonIterations = 5;
  for (int step = 0; step < 360; ++step) stepFem(b, p, {}, 1.0 / 240, ws);
  int inverted = 0;
  for (const auto& t : b.tets) inverted += tetSignedVolume(b.x[t[0]], b.x[t[1]], b.x[t[2]], b.x[t[3]]) <= 0;
  EXPECT_EQ(inverted, 0);
  EXPECT_NEAR(totalVolume(b), 0.027, 0.02 * 0.027);
}

TEST(FemFixed, HangingBarCarriesItsWeight) {
  // A bar hanging from fixed top nodes settles (mass damping) to static equilibrium: the support
  // force (elastic force on the fixed nodes) equals the weight of the free nodes.
  const GridMesh g = kuhnBox(1, 4, 1, 0.05);
  FemMaterial mat;
  mat.youngsModulus = 2e4;
  mat.massDamping = 8.0;
  FemBody b = makeFemBody(g.x, g.tets, mat);
  double freeMass = 0;
  for (std::size_t i = 0; i < b.x.size(); ++i) {
    b.fixed[i] = b.restX[i].y() > 0.2 - 1e-9;
    if (!b.fixed[i]) freeMass += b.mass[i];
  }
  FemParams p;
  p.newtonIterations = 3;
  FemWorkspace ws;
  for (int step = 0; step < 720; ++step) stepFem(b, p, {}, 1.0 / 240, ws);
  std::vector<Vec3d> f;
  computeElasticForces(b, f, ws, 20);
  Vec3d support = Vec3d::Zero();
  for (std::size_t i = 0; i < b.x.size(); ++i)
    if (b.fixed[i]) {
      EXPECT_EQ(b.x[i], b.restX[i]);
      support += f[i];
    }
  EXPECT_NEAR(support.y(), -9.81 * freeMass, 1e-3 * 9.81 * freeMass);
  EXPECT_LT(b.x[0].y(), b.restX[0].y() - 1e-4);  // the bottom did sag
}

ShapeDef flatTorus(const Vec3d& c) {
  ShapeDef s;
  s.kind = ShapeKind::Torus;
  s.center = c;
  s.axis = Vec3d::UnitY();
  s.radius = 0.3;
  s.minorRadius = 0.1;
  return s;
}

TetMesh torusMesh(double h0, int depth, const Vec3d& c) {
  const ShapeDef s = flatTorus(c);
  Vec3d lo, hi;
  shapeBounds(s, lo, hi);
  const BccLattice lat = bccLatticeAround(lo, hi, h0, depth, 1);
  return buildTetMesh(lat, [&](const Vec3d& x) { return signedDistance(s, x); });
}

Vec3d centreOfMass(const FemBody& b) {
  Vec3d c = Vec3d::Zero();
  double m = 0;
  for (std::size_t i = 0; i < b.x.size(); ++i) { c += b.mass[i] * b.x[i]; m += b.mass[i]; }
  return c / m;
}

double kineticEnergy(const FemBody& b) {
  double k = 0;
  for (std::size_t i = 0; i < b.x.size(); ++i) k += 0.5 * b.mass[i] * b.v[i].squaredNorm();
  return k;
}

// A flat elastic torus (tube radius 0.1 m) dropped from a centre height of 0.5 m bounces lower than it
// fell and comes to rest lying on the ground: its kinetic energy is then a tiny fraction of the m g h it
// gained in the fall, and its centre sits at the tube radius (less the sag under its own weight).
TEST(FemContact, TorusBouncesLowerAndStaysAboveGround) {
  const double h0 = 0.5, tube = 0.1;
  const TetMesh mesh = torusMesh(0.05, 0, Vec3d(0, h0, 0));
  FemMaterial mat;
  mat.youngsModulus = 2e5;
  mat.stiffnessDamping = 0.002;
  FemBody b = makeFemBody(mesh, mat);
  const std::vector<KinematicObject> ground = {groundPlane(0.0, 0.5)};
  FemWorkspace ws;
  FemParams p;
  p.newtonIterations = 2;
  const double y0 = centreOfMass(b).y();
  // Contact is on the mesh's nodes, and the lattice's elements reach past the torus's surface (by up to a
  // cube, 0.05 m, below it): at rest the centre lies between the tube radius and the depth of the lowest
  // node below it at the start (the body settles on its overhanging elements).
  double lowest0 = 1e9;
  for (const auto& x : b.x) lowest0 = std::min(lowest0, x.y());
  const double restHeight = y0 - lowest0;
  double mass = 0;
  for (double m : b.mass) mass += m;
  const double fallEnergy = mass * 9.81 * (y0 - restHeight);
  double minY = 1e9, yAfterImpact = -1e9, vUp = 0;
  bool impacted = false;
  const double dt = 1.0 / 240;
  const int steps = 240;
  double yAt09 = 0;
  for (int step = 0; step < steps; ++step) {
    p.time = step * dt;
    const FemStepStats st = stepFem(b, p, ground, dt, ws);
    EXPECT_FALSE(st.solverFailed);
    for (const auto& x : b.x) minY = std::min(minY, x.y());
    if (st.contacts > 0) impacted = true;
    Vec3d vc = Vec3d::Zero();
    double m = 0;
    for (std::size_t i = 0; i < b.x.size(); ++i) { vc += b.mass[i] * b.v[i]; m += b.mass[i]; }
    vc /= m;
    if (impacted) { vUp = std::max(vUp, vc.y()); yAfterImpact = std::max(yAfterImpact, centreOfMass(b).y()); }
    if (step == 215) yAt09 = centreOfMass(b).y();
  }
  const double ke = kineticEnergy(b), yRest = centreOfMass(b).y();
  std::printf("torus: %zu tets, COM y0 %.3f, highest after impact %.3f, max upward COM speed %.3f, min node y %.2e; "
              "after %.1f s: kinetic energy %.3e J = %.2e of m g h, COM y %.4f m (tube radius %.2f, lowest node %.4f m below "
              "the centre at the start); moved %.1e m in the last 0.1 s\n", b.tetCount(), y0, yAfterImpact, vUp, minY,
              steps * dt, ke, ke / fallEnergy, yRest, tube, restHeight, std::abs(yRest - yAt09));
  ASSERT_TRUE(impacted);
  EXPECT_GE(minY, -1e-9);           // contact projection keeps every node above the ground
  EXPECT_GT(vUp, 0.1);              // the elastic torus bounced (COM moving up at > 0.1 m/s)
  EXPECT_LT(yAfterImpact, y0 - 0.1);// but lower than it fell
  // At rest lying on the ground (measured: 5.4e-7 of m g h left, centre at 0.1227 m, settling by 2e-4 m
  // in the last 0.1 s).
  EXPECT_LT(ke, 1e-5 * fallEnergy);
  EXPECT_LT(std::abs(yRest - yAt09), 1e-3);
  EXPECT_GT(yRest, tube);
  EXPECT_LT(yRest, restHeight);
}

TEST(FemContact, StableAtLargeSteps) {
  // Backward Euler at a frame-sized step (1/30 s, 8x the usual substep) on a stiff torus: no blow-up,
  // nothing below the ground, and it comes to rest on it.
  const TetMesh mesh = torusMesh(0.05, 0, Vec3d(0, 0.3, 0));
  FemMaterial mat;
  mat.youngsModulus = 1e6;
  FemBody b = makeFemBody(mesh, mat);
  FemWorkspace ws;
  FemParams p;
  p.newtonIterations = 4;  // the contact active set needs a few iterations at such steps
  const double dt = 1.0 / 30;
  for (int step = 0; step < 60; ++step) {
    p.time = step * dt;
    stepFem(b, p, {groundPlane()}, dt, ws);
  }
  double minY = 1e9, maxY = -1e9, restLo = 1e9, restHi = -1e9;
  for (const auto& x : b.restX) { restLo = std::min(restLo, x.y()); restHi = std::max(restHi, x.y()); }
  int inverted = 0;
  for (const auto& t : b.tets) inverted += tetSignedVolume(b.x[t[0]], b.x[t[1]], b.x[t[2]], b.x[t[3]]) <= 0;
  EXPECT_EQ(inverted, 0);
  for (const auto& x : b.x) {
    ASSERT_TRUE(x.allFinite());
    minY = std::min(minY, x.y());
    maxY = std::max(maxY, x.y());
  }
  EXPECT_GE(minY, -1e-9);
  // The mesh keeps its thickness: not crushed by the impact at 2 m/s, not exploded.
  EXPECT_NEAR(maxY - minY, restHi - restLo, 0.03 * (restHi - restLo));
  double m = 0;
  for (double mi : b.mass) m += mi;
  EXPECT_LT(femKineticEnergy(b), 1e-3 * m * 9.81 * 0.3);
}

TEST(FemSolvers, CgMatchesCholmod) {
  const TetMesh mesh = torusMesh(0.04, 0, Vec3d::Zero());
  FemMaterial mat;
  mat.stiffnessDamping = 0.01;
  mat.massDamping = 0.5;
  FemBody b0 = makeFemBody(mesh, mat);
  // A deformed, moving state: twist about y and stretch, with a swirling velocity.
  for (std::size_t i = 0; i < b0.x.size(); ++i) {
    const Vec3d X = b0.restX[i];
    const Eigen::Matrix3d R = Eigen::AngleAxisd(2.0 * X.x(), Vec3d::UnitY()).toRotationMatrix();
    b0.x[i] = R * Vec3d(1.1 * X.x(), 0.9 * X.y(), X.z());
    b0.v[i] = Vec3d(-X.z(), 0.5 * X.x(), X.x());
  }
  FemBody bc = b0, bg = b0;
  FemParams p;
  p.solver = FemLinearSolver::Cholmod;
  FemWorkspace w1, w2;
  // Three steps with the same workspace: the later CHOLMOD factorizations reuse the first one's
  // symbolic analysis (same pattern, new values) and must still match CG.
  FemStepStats st;
  for (int step = 0; step < 3; ++step) {
    p.solver = FemLinearSolver::Cholmod;
    EXPECT_FALSE(stepFem(bc, p, {}, 1.0 / 120, w1).solverFailed);
    p.solver = FemLinearSolver::ConjugateGradient;
    p.cgTolerance = 1e-12;
    st = stepFem(bg, p, {}, 1.0 / 120, w2);
  }
  EXPECT_GT(st.cgIterations, 0);
  double dx = 0, dv = 0;
  for (std::size_t i = 0; i < b0.x.size(); ++i) {
    dx = std::max(dx, (bc.x[i] - bg.x[i]).norm());
    dv = std::max(dv, (bc.v[i] - bg.v[i]).norm());
  }
  std::printf("CG (%d iterations) vs CHOLMOD: max |dx| %.2e m, max |dv| %.2e m/s, %zu tets\n", st.cgIterations, dx, dv,
              b0.tetCount());
  EXPECT_LT(dx, 3e-6 * (1.0 / 120));
  EXPECT_LT(dv, 3e-6);
}

TEST(FemDeterminism, SameResultAtOneAndTwoThreads) {
  const TetMesh mesh = torusMesh(0.05, 0, Vec3d(0, 0.12, 0));
  FemBody b0 = makeFemBody(mesh, FemMaterial{});
  const std::vector<KinematicObject> ground = {groundPlane(0.0)};
  auto run = [&](int threads) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
    FemBody b = b0;
    FemWorkspace ws;
    FemParams p;
    p.grain = 64;  // many blocks, so 2 threads really split the work
    for (int s = 0; s < 20; ++s) { p.time = s / 120.0; stepFem(b, p, ground, 1.0 / 120, ws); }
    return b;
  };
  const FemBody a = run(1), c = run(2);
  for (std::size_t i = 0; i < a.x.size(); ++i) {
    ASSERT_EQ(a.x[i], c.x[i]);
    ASSERT_EQ(a.v[i], c.v[i]);
  }
}

// A body weighs what its embedded surface encloses (FemMaterial::embeddedMass): the elements the surface
// crosses count their inside part only, so the total mass is density times the embedded volume (the mesh's
// own volume is larger), and a node whose elements are all but outside keeps only the floor.
TEST(FemMass, MassesFollowTheEmbeddedVolume) {
  ShapeDef s;
  s.kind = ShapeKind::Sphere;
  s.center = Vec3d::Constant(0.5);
  s.radius = 0.2;
  const BccLattice lat = bccLatticeAround(Vec3d::Constant(0.3), Vec3d::Constant(0.7), 0.05, 2);
  const TetMesh mesh = buildTetMesh(lat, [&](const Vec3d& p) { return signedDistance(s, p); });
  FemMaterial m;
  m.density = 900;
  m.massFloorFraction = 0;  // the sum is then exact
  const FemBody embedded = makeFemBody(mesh, m);
  m.embeddedMass = false;
  const FemBody whole = makeFemBody(mesh, m);
  double me = 0, mw = 0;
  for (double x : embedded.mass) me += x;
  for (double x : whole.mass) mw += x;
  const EmbeddedSurface surf = marchingTetrahedra(mesh, mesh.nodePhi);
  const double enclosed = enclosedVolume(surf.vertices, surf.triangles);
  std::printf("[mass] embedded %.4f kg, density x enclosed volume %.4f kg, whole elements %.4f kg\n", me,
              900 * enclosed, mw);
  EXPECT_NEAR(me / (900 * enclosed), 1.0, 1e-6);
  EXPECT_GT(mw, 1.05 * me);
}

}  // namespace
}  // namespace mb
