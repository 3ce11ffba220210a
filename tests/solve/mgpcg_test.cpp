// MGPCG (engine/solve/mgpcg.h) against the direct CHOLMOD solve and against its own targets: iteration
// counts that do not grow with the grid, a true residual below the tolerance, bit-identical results at 1
// and 2 threads, and the singular (enclosed) case.
#include "engine/solve/cholmod_solver.h"
#include "engine/solve/mgpcg.h"

#include <Eigen/SparseCholesky>
#include <gtest/gtest.h>

#include <array>
#include <tbb/global_control.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <vector>

namespace mb {
namespace {

constexpr std::uint8_t kF = std::uint8_t(CellKind::Fluid);
constexpr std::uint8_t kS = std::uint8_t(CellKind::Solid);
constexpr std::uint8_t kA = std::uint8_t(CellKind::Air);

DomainBoundary wallsOpenTop() {
  DomainBoundary b;
  b.fill(BoundaryKind::Wall);
  b[int(Side::YMax)] = BoundaryKind::Open;
  return b;
}

/// Fluid everywhere, a Solid sphere of radius r (cells) at the centre.
Array3u8 sphereKinds(int nx, int ny, int nz, double r) {
  Array3u8 k;
  k.resize(nx, ny, nz, kF);
  for (int z = 0; z < nz; ++z)
    for (int y = 0; y < ny; ++y)
      for (int x = 0; x < nx; ++x) {
        const double dx = x + 0.5 - nx / 2.0, dy = y + 0.5 - ny / 2.0, dz = z + 0.5 - nz / 2.0;
        if (dx * dx + dy * dy + dz * dz < r * r) k(x, y, z) = kS;
      }
  return k;
}

Array3d randomRhs(const Array3u8& kind, unsigned seed) {
  Array3d b;
  b.resize(kind.nx, kind.ny, kind.nz, 0.0);
  std::mt19937 gen(seed);
  std::uniform_real_distribution<double> d(-1.0, 1.0);
  for (std::size_t c = 0; c < b.size(); ++c) b.data[c] = kind.data[c] == kF ? d(gen) : 0.0;
  return b;
}

/// Independent check of ||P b - A x|| / ||P b|| (P: mean removal on enclosed components).
double trueRelativeResidual(const PoissonSystem& s, const Array3d& b, const Array3d& x) {
  Array3d pb = b, ax;
  for (std::size_t c = 0; c < pb.size(); ++c) if (!s.isFluid(c)) pb.data[c] = 0.0;
  removeEnclosedMeans(s, pb.ptr());
  ax.resize(s.nx, s.ny, s.nz, 0.0);
  applyPoisson(s, x.ptr(), ax.ptr());
  double rr = 0, bb = 0;
  for (std::size_t c = 0; c < pb.size(); ++c) { rr += (pb.data[c] - ax.data[c]) * (pb.data[c] - ax.data[c]); bb += pb.data[c] * pb.data[c]; }
  return std::sqrt(rr / bb);
}

// M symmetric and positive: (M a) . c = a . (M c) to float rounding (the V-cycle runs in float), a . M a > 0.
void expectSymmetricPositivePreconditioner(MgpcgSolver& mg, const Array3u8& kind, unsigned seedA, unsigned seedC) {
  const Array3d a = randomRhs(kind, seedA), c = randomRhs(kind, seedC);
  Array3d ma, mc;
  mg.applyPreconditioner(a, ma);
  mg.applyPreconditioner(c, mc);
  double d1 = 0, d2 = 0, n1 = 0, n2 = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    d1 += ma.data[i] * c.data[i]; d2 += a.data[i] * mc.data[i];
    n1 += ma.data[i] * a.data[i]; n2 += mc.data[i] * c.data[i];
  }
  EXPECT_GT(n1, 0.0);
  EXPECT_GT(n2, 0.0);
  EXPECT_NEAR(d1, d2, 1e-5 * std::sqrt(n1 * n2));
}

double relativeDifference(const Array3d& a, const Array3d& b) {
  double dd = 0, bb = 0;
  for (std::size_t c = 0; c < a.size(); ++c) { dd += (a.data[c] - b.data[c]) * (a.data[c] - b.data[c]); bb += b.data[c] * b.data[c]; }
  return std::sqrt(dd / bb);
}

TEST(Mgpcg, AgreesWithCholmodWithSphereAndOpenSide) {
  const Array3u8 kind = sphereKinds(24, 24, 24, 6.0);
  const DomainBoundary bc = wallsOpenTop();
  const Array3d b = randomRhs(kind, 1);
  MgpcgSolver mg;
  MgpcgOptions o;
  o.tolerance = 1e-8;
  mg.setup(kind, bc, o);
  EXPECT_GE(mg.levelCount(), 3);
  Array3d x;
  const MgpcgStats st = mg.solve(b, x);
  ASSERT_TRUE(st.converged);
  CholmodPoissonSolver ch;
  ch.setup(mg.system());
  Array3d xd;
  ch.solve(b, xd);
  EXPECT_LT(relativeDifference(x, xd), 1e-6);
  EXPECT_LT(trueRelativeResidual(mg.system(), b, xd), 1e-12);  // the reference itself is exact
  // At the default tolerance the error is still small.
  o.tolerance = 1e-6;
  mg.setOptions(o);
  mg.solve(b, x);
  EXPECT_LT(relativeDifference(x, xd), 1e-5);
}

TEST(Mgpcg, IterationsStayFlatAndResidualIsTrue) {
  const DomainBoundary bc = wallsOpenTop();
  int its[2] = {0, 0};
  const int sizes[2] = {32, 64};
  for (int s = 0; s < 2; ++s) {
    const int n = sizes[s];
    const Array3u8 kind = sphereKinds(n, n, n, n / 6.0);
    MgpcgSolver mg;
    mg.setup(kind, bc);
    const Array3d b = randomRhs(kind, 7 + unsigned(n));
    Array3d x;
    const MgpcgStats st = mg.solve(b, x);
    EXPECT_TRUE(st.converged) << n;
    EXPECT_LE(st.iterations, 12) << n;
    EXPECT_LT(st.relativeResidual, 1e-6) << n;
    EXPECT_LT(trueRelativeResidual(mg.system(), b, x), 1e-6) << n;
    its[s] = st.iterations;
  }
  EXPECT_LE(its[1], its[0] + 2);
}

TEST(Mgpcg, BoundarySmoothingAroundSolidCellsSavesIterations) {
  // Solid spheres (obstacles, Neumann) at an odd offset, so the coarse levels see them only where a whole
  // block is Solid: the Gauss-Seidel band around their cells (MgpcgOptions::bandSweeps) takes what Jacobi
  // and the coarse correction leave there. Measured at 96^3: 9 iterations without the band, 7 with; the
  // benchmark's 256^3 smoke around a sphere 9 -> 6 (1.15 -> 0.84 s on 2 threads).
  const int n = 96;
  Array3u8 kind;
  kind.resize(n, n, n, kF);
  for (int z = 0; z < n; ++z)
    for (int y = 0; y < n; ++y)
      for (int x = 0; x < n; ++x)
        for (const double cx : {29.3, 61.7}) {
          const double dx = x + 0.5 - cx, dy = y + 0.5 - 47.3, dz = z + 0.5 - 45.1;
          if (dx * dx + dy * dy + dz * dz < 13.2 * 13.2) kind(x, y, z) = kS;
        }
  const Array3d b = randomRhs(kind, 41);
  int its[2] = {0, 0};
  for (const int sweeps : {0, 4}) {
    MgpcgOptions o;
    o.bandSweeps = sweeps;
    MgpcgSolver mg;
    mg.setup(kind, wallsOpenTop(), o);
    Array3d x;
    const MgpcgStats st = mg.solve(b, x);
    std::printf("[mgpcg] two solid spheres at 96^3, band sweeps %d: %d iterations\n", sweeps, st.iterations);
    if (sweeps) expectSymmetricPositivePreconditioner(mg, kind, 42, 43);
    EXPECT_TRUE(st.converged);
    EXPECT_LT(trueRelativeResidual(mg.system(), b, x), 1e-6);
    its[sweeps ? 1 : 0] = st.iterations;
  }
  EXPECT_LT(its[1], its[0]);
}

TEST(Mgpcg, OddGridWithOpenSidesSolvesAsIfPaddedWithAir) {
  // On the far side of an odd axis a coarse cell covers one fine cell, and beyond an Open side its missing
  // half is air: the hierarchy must be the one of the grid padded with Air cells to even sizes (the same
  // iterations and solution), and converge about as fast as an even grid. Before, those cells stayed Fluid
  // and the odd grid took 12 iterations against the even grid's 7.
  DomainBoundary open{};
  open.fill(BoundaryKind::Open);
  open[2] = BoundaryKind::Wall;
  const int n[3] = {81, 121, 81}, pad[3] = {88, 128, 88};
  Array3u8 kind, padded;
  kind.resize(n[0], n[1], n[2], kF);
  padded.resize(pad[0], pad[1], pad[2], std::uint8_t(CellKind::Air));
  const Array3d b = randomRhs(kind, 51);
  Array3d bp;
  bp.resize(pad[0], pad[1], pad[2], 0.0);
  for (int k = 0; k < n[2]; ++k)
    for (int j = 0; j < n[1]; ++j)
      for (int i = 0; i < n[0]; ++i) {
        padded(i, j, k) = kF;
        bp(i, j, k) = b(i, j, k);
      }
  MgpcgSolver odd, even, pd;
  odd.setup(kind, open);
  pd.setup(padded, open);
  Array3u8 evenKind;
  evenKind.resize(n[0] - 1, n[1] - 1, n[2] - 1, kF);
  even.setup(evenKind, open);
  Array3d x, xp, xe;
  const MgpcgStats so = odd.solve(b, x), sp = pd.solve(bp, xp), se = even.solve(randomRhs(evenKind, 51), xe);
  std::printf("[mgpcg] open smoke 81 x 121 x 81: %d iterations; padded with air to 88 x 128 x 88: %d; 80 x 120 x 80: %d\n",
              so.iterations, sp.iterations, se.iterations);
  EXPECT_TRUE(so.converged);
  EXPECT_LT(trueRelativeResidual(odd.system(), b, x), 1e-6);
  EXPECT_EQ(so.iterations, sp.iterations);
  double diff = 0, norm = 0;
  for (int k = 0; k < n[2]; ++k)
    for (int j = 0; j < n[1]; ++j)
      for (int i = 0; i < n[0]; ++i) {
        diff = std::max(diff, std::abs(x(i, j, k) - xp(i, j, k)));
        norm = std::max(norm, std::abs(x(i, j, k)));
      }
  EXPECT_LT(diff, 1e-6 * norm);
  EXPECT_LE(so.iterations, se.iterations + 1);
  expectSymmetricPositivePreconditioner(odd, kind, 52, 53);
}

TEST(Mgpcg, SmoothRightHandSideReachesTrueTolerance) {
  // Smooth b is where float CG loses its accuracy; the double CG vectors must still give a true 1e-6.
  const int n = 64;
  Array3u8 kind;
  kind.resize(n, n, n, kF);
  Array3d b;
  b.resize(n, n, n, 0.0);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) b(i, j, k) = std::cos(M_PI * (i + 0.5) / n) * std::cos(M_PI * (k + 0.5) / n);
  MgpcgSolver mg;
  mg.setup(kind, wallsOpenTop());
  Array3d x;
  const MgpcgStats st = mg.solve(b, x);
  EXPECT_TRUE(st.converged);
  EXPECT_LT(trueRelativeResidual(mg.system(), b, x), 1e-6);
}

TEST(Mgpcg, NonPowerOfTwoSizes) {
  struct Case { int nx, ny, nz; };
  for (const Case c : {Case{48, 96, 48}, Case{37, 21, 29}}) {
    Array3u8 kind = sphereKinds(c.nx, c.ny, c.nz, std::min({c.nx, c.ny, c.nz}) / 5.0);
    // Some Air (a free surface) in the top layers.
    for (int k = 0; k < c.nz; ++k)
      for (int i = 0; i < c.nx; ++i) kind(i, c.ny - 1, k) = kA;
    DomainBoundary bc;
    bc.fill(BoundaryKind::Wall);
    bc[int(Side::XMin)] = BoundaryKind::Open;
    MgpcgSolver mg;
    mg.setup(kind, bc);
    const Array3d b = randomRhs(kind, 3);
    Array3d x;
    const MgpcgStats st = mg.solve(b, x);
    EXPECT_TRUE(st.converged) << c.nx << "x" << c.ny << "x" << c.nz;
    EXPECT_LE(st.iterations, 14);
    EXPECT_LT(trueRelativeResidual(mg.system(), b, x), 1e-6);
    if (c.nx * c.ny * c.nz < 40000) {
      CholmodPoissonSolver ch;
      ch.setup(mg.system());
      Array3d xd;
      ch.solve(b, xd);
      EXPECT_LT(relativeDifference(x, xd), 1e-5);
    }
  }
}

TEST(Mgpcg, BitIdenticalAtOneAndTwoThreads) {
  const Array3u8 kind = sphereKinds(40, 40, 40, 7.0);
  const Array3d b = randomRhs(kind, 11);
  Array3d x1, x2;
  MgpcgStats s1, s2;
  {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 1);
    MgpcgSolver mg;
    mg.setup(kind, wallsOpenTop());
    s1 = mg.solve(b, x1);
  }
  {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 2);
    MgpcgSolver mg;
    mg.setup(kind, wallsOpenTop());
    s2 = mg.solve(b, x2);
  }
  EXPECT_EQ(s1.iterations, s2.iterations);
  EXPECT_EQ(s1.relativeResidual, s2.relativeResidual);
  ASSERT_EQ(x1.size(), x2.size());
  EXPECT_EQ(std::memcmp(x1.ptr(), x2.ptr(), x1.size() * sizeof(double)), 0);
}

TEST(Mgpcg, ClosedBoxWithSphereConverges) {
  const Array3u8 kind = sphereKinds(48, 48, 48, 8.0);
  DomainBoundary bc;
  bc.fill(BoundaryKind::Wall);
  MgpcgSolver mg;
  mg.setup(kind, bc);
  ASSERT_EQ(mg.system().enclosedComponentCount(), 1);
  Array3d b = randomRhs(kind, 8);
  removeEnclosedMeans(mg.system(), b.ptr());  // compatible
  Array3d x;
  const MgpcgStats st = mg.solve(b, x);
  EXPECT_TRUE(st.converged);
  EXPECT_LE(st.iterations, 12);
  EXPECT_LT(trueRelativeResidual(mg.system(), b, x), 1e-6);
}

TEST(Mgpcg, ClosedBoxesAreSolvedOnTheirRange) {
  // Two enclosed chambers (a Solid wall at x = 15 splits the box), all sides Walls: A is singular on each.
  const int n = 32;
  Array3u8 kind;
  kind.resize(n, n, n, kF);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j) kind(15, j, k) = kS;
  DomainBoundary bc;
  bc.fill(BoundaryKind::Wall);
  MgpcgSolver mg;
  mg.setup(kind, bc);
  EXPECT_EQ(mg.system().enclosedComponentCount(), 2);
  // A compatible right-hand side (zero mean per chamber) ...
  Array3d b = randomRhs(kind, 5);
  removeEnclosedMeans(mg.system(), b.ptr());
  Array3d x;
  MgpcgStats st = mg.solve(b, x);
  EXPECT_TRUE(st.converged);
  // A one-cell wall vanishes on the coarse levels (a coarse cell with a Fluid child is Fluid), so the
  // preconditioner couples the chambers: slower than the open cases, but still bounded.
  EXPECT_LE(st.iterations, 20);
  EXPECT_LT(trueRelativeResidual(mg.system(), b, x), 1e-6);
  // ... and an incompatible one: its mean is removed, the solution has zero mean per chamber.
  for (std::size_t c = 0; c < b.size(); ++c) if (kind.data[c] == kF) b.data[c] += (c % n < 15) ? 0.3 : -0.1;
  st = mg.solve(b, x);
  EXPECT_TRUE(st.converged);
  double m0 = 0, m1 = 0;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) (i < 15 ? m0 : m1) += (i == 15 ? 0.0 : x(i, j, k));
  EXPECT_NEAR(m0, 0.0, 1e-8 * n * n * n);
  EXPECT_NEAR(m1, 0.0, 1e-8 * n * n * n);
  CholmodPoissonSolver ch;
  ch.setup(mg.system());
  Array3d xd;
  ch.solve(b, xd);
  EXPECT_LT(relativeDifference(x, xd), 1e-5);
}

TEST(Mgpcg, PreconditionerIsSymmetric) {
  const Array3u8 kind = sphereKinds(30, 26, 22, 5.0);
  MgpcgSolver mg;
  mg.setup(kind, wallsOpenTop());
  expectSymmetricPositivePreconditioner(mg, kind, 21, 22);
}

TEST(Mgpcg, NonFiniteInputStopsAtOnce) {
  const Array3u8 kind = sphereKinds(16, 16, 16, 3.0);
  MgpcgSolver mg;
  mg.setup(kind, wallsOpenTop());
  Array3d b = randomRhs(kind, 2);
  b(1, 2, 3) = std::nan("");
  Array3d x;
  const MgpcgStats st = mg.solve(b, x);
  EXPECT_FALSE(st.finite);
  EXPECT_FALSE(st.converged);
  EXPECT_LE(st.iterations, 1);
}

// ---- Free surface (ghost fluid, poisson.h applyGhostFluid) ----

/// Liquid level set sampled at cell centres of an n^3 unit tank, phi(x, y, z) in cell units.
template <class F>
Array3f liquidPhi(int n, F f) {
  Array3f phi;
  phi.resize(n, n, n);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) phi(i, j, k) = float(f((i + 0.5) / n, (j + 0.5) / n, (k + 0.5) / n) * n);
  return phi;
}

/// Signed distance to the box [-1, hx] x [-1, hy] x [-1, hz] (a liquid block against the x-, y-, z- walls).
double cornerBox(double x, double y, double z, double hx, double hy, double hz) {
  const double dx = x - hx, dy = y - hy, dz = z - hz;
  const double out = std::sqrt(std::max(dx, 0.0) * std::max(dx, 0.0) + std::max(dy, 0.0) * std::max(dy, 0.0) +
                               std::max(dz, 0.0) * std::max(dz, 0.0));
  return out + std::min(std::max({dx, dy, dz}), 0.0);
}

/// A dam break: a liquid block in a corner of a closed tank, its faces at sub-cell positions.
Array3f damBreakPhi(int n) {
  return liquidPhi(n, [](double x, double y, double z) { return cornerBox(x, y, z, 0.4137, 0.6291, 0.3773); });
}

/// A pool (surface at y = 0.3117) with a spherical blob falling into it.
Array3f poolAndBlobPhi(int n) {
  return liquidPhi(n, [](double x, double y, double z) {
    const double pool = y - 0.3117;
    const double blob = std::sqrt((x - 0.53) * (x - 0.53) + (y - 0.68) * (y - 0.68) + (z - 0.47) * (z - 0.47)) - 0.137;
    return std::min(pool, blob);
  });
}

Array3u8 kindsFromPhi(const Array3f& phi) {
  Array3u8 k;
  k.resize(phi.nx, phi.ny, phi.nz);
  for (std::size_t c = 0; c < phi.size(); ++c) k.data[c] = phi.data[c] < 0.0f ? kF : kA;
  return k;
}

DomainBoundary closedTank() {
  DomainBoundary b;
  b.fill(BoundaryKind::Wall);
  return b;
}

TEST(MgpcgFreeSurface, GhostFluidDiagonalIsOneOverTheta) {
  // A flat surface at y = 0.2617 (2.09 cells) in an 8^3 tank: the top Fluid layer j = 1 has phi = -0.59
  // cells, the Air above +0.41, so theta = 0.59 and that face weighs 1.68 instead of 1.
  const int n = 8;
  const Array3f phi = liquidPhi(n, [](double, double y, double) { return y - 0.2617; });
  const Array3u8 kind = kindsFromPhi(phi);
  PoissonSystem s;
  buildPoissonSystem(kind, closedTank(), s);
  const PoissonSystem plain = s;
  applyGhostFluid(s, phi);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        if (kind(i, j, k) != kF) { EXPECT_EQ(s.diag(i, j, k), 0.0f); continue; }
        if (kind(i, j + 1, k) != kA) { EXPECT_EQ(s.diag(i, j, k), plain.diag(i, j, k)); continue; }
        const double theta = double(phi(i, j, k)) / (double(phi(i, j, k)) - double(phi(i, j + 1, k)));
        EXPECT_GT(theta, 0.0);
        EXPECT_LE(theta, 1.0);
        EXPECT_NEAR(s.diag(i, j, k), plain.diag(i, j, k) - 1.0 + 1.0 / theta, 1e-5 / theta);
        EXPECT_NEAR(s.invDiag(i, j, k) * s.diag(i, j, k), 1.0, 1e-6);
        EXPECT_NEAR(theta, 0.5936, 1e-3);
      }
  // Idempotent: a second application with the same phi changes nothing.
  const Array3f d1 = s.diag;
  applyGhostFluid(s, phi);
  EXPECT_EQ(s.diag.data, d1.data);
}

TEST(MgpcgFreeSurface, AgreesWithCholmodOnGhostFluidSystem) {
  const int n = 24;
  const Array3f phi = poolAndBlobPhi(n);
  const Array3u8 kind = kindsFromPhi(phi);
  MgpcgSolver mg;
  MgpcgOptions o;
  o.tolerance = 1e-9;
  mg.setup(kind, closedTank(), o, &phi);
  ASSERT_TRUE(mg.system().ghostFluid);
  ASSERT_EQ(mg.system().enclosedComponentCount(), 0);
  const Array3d b = randomRhs(kind, 31);
  Array3d x;
  const MgpcgStats st = mg.solve(b, x);
  ASSERT_TRUE(st.converged);
  CholmodPoissonSolver ch;
  ch.setup(mg.system());  // assembles from the ghost-fluid diagonal
  Array3d xd;
  ch.solve(b, xd);
  EXPECT_LT(trueRelativeResidual(mg.system(), b, xd), 1e-12);
  EXPECT_LT(relativeDifference(x, xd), 1e-7);
}

TEST(MgpcgFreeSurface, DamBreakAndFallingBlobConvergeIn15Iterations) {
  // The brief's target: <= 15 MGPCG iterations to a true relative residual of 1e-6 at 64^3 and 128^3.
  struct Case { const char* name; int n; Array3f (*phi)(int); };
  for (const Case c : {Case{"dam break", 64, damBreakPhi}, Case{"pool + blob", 64, poolAndBlobPhi},
                       Case{"dam break", 128, damBreakPhi}, Case{"pool + blob", 128, poolAndBlobPhi}}) {
    const Array3f phi = c.phi(c.n);
    const Array3u8 kind = kindsFromPhi(phi);
    MgpcgSolver mg;
    mg.setup(kind, closedTank(), {}, &phi);
    const Array3d b = randomRhs(kind, 40 + unsigned(c.n));
    Array3d x;
    const MgpcgStats st = mg.solve(b, x);
    std::printf("[mgpcg] %s %d^3 ghost fluid: %d iterations, residual %.2e\n", c.name, c.n, st.iterations,
                st.relativeResidual);
    EXPECT_TRUE(st.converged) << c.name << " " << c.n;
    EXPECT_LE(st.iterations, 15) << c.name << " " << c.n;
    EXPECT_LT(trueRelativeResidual(mg.system(), b, x), 1e-6) << c.name << " " << c.n;
  }
}

TEST(MgpcgFreeSurface, SurfaceVeryNearCellCentresStillConverges) {
  // The surface 1e-6 dx above a row of cell centres: theta = 1e-6 is clamped to kGhostFluidThetaMin (1e-4),
  // the diagonal there is ~1e4. 1e-4 dx: at the clamp. 1e-2 dx above: unclamped, diagonal ~100.
  const int n = 48;
  for (const double eps : {1e-6, 1e-4, 1e-2}) {
    const double h = (20 + 0.5 + eps) / n;
    const Array3f phi = liquidPhi(n, [&](double x, double y, double z) {
      return std::min(y - h, std::sqrt((x - 0.5) * (x - 0.5) + (y - 0.75) * (y - 0.75) + (z - 0.5) * (z - 0.5)) - 0.1);
    });
    const Array3u8 kind = kindsFromPhi(phi);
    MgpcgSolver mg;
    mg.setup(kind, closedTank(), {}, &phi);
    float maxDiag = 0;
    for (float d : mg.system().diag.data) maxDiag = std::max(maxDiag, d);
    EXPECT_GT(maxDiag, eps < 1e-3 ? 0.9f / kGhostFluidThetaMin : 90.0f);
    EXPECT_LE(maxDiag, 5.0f + 1.0f / kGhostFluidThetaMin);
    const Array3d b = randomRhs(kind, 50);
    Array3d x;
    const MgpcgStats st = mg.solve(b, x);
    std::printf("[mgpcg] surface %.0e dx above cell centres: %d iterations (max diagonal %.0f)\n", eps,
                st.iterations, maxDiag);
    EXPECT_TRUE(st.converged);
    // 7 iterations at all three (2026-12-24); with every cell damped at the interior weight, 14 at the
    // diagonal of 1e4 and 8 at 105 (Impl::ghostFluidSmoothing).
    EXPECT_LE(st.iterations, 10);
    EXPECT_LT(trueRelativeResidual(mg.system(), b, x), 1e-6);
  }
}

TEST(MgpcgFreeSurface, PreconditionerIsSymmetricWithGhostFluid) {
  const int n = 30;
  const Array3f phi = damBreakPhi(n);
  const Array3u8 kind = kindsFromPhi(phi);
  MgpcgSolver mg;
  mg.setup(kind, closedTank(), {}, &phi);
  expectSymmetricPositivePreconditioner(mg, kind, 61, 62);
}

TEST(MgpcgFreeSurface, UpdatingPhiMatchesAFreshSetup) {
  // Same kinds, the surface moved inside its cells: updateGhostFluid() must give what setup() gives.
  const int n = 32;
  const Array3f phi0 = liquidPhi(n, [](double, double y, double) { return y - 0.4102; });
  const Array3f phi1 = liquidPhi(n, [](double x, double y, double) { return y - 0.4102 - 0.01 * std::sin(6 * x); });
  ASSERT_EQ(kindsFromPhi(phi0).data, kindsFromPhi(phi1).data);
  const Array3u8 kind = kindsFromPhi(phi0);
  MgpcgSolver a, b;
  a.setup(kind, closedTank(), {}, &phi0);
  a.updateGhostFluid(phi1);
  b.setup(kind, closedTank(), {}, &phi1);
  EXPECT_EQ(a.system().diag.data, b.system().diag.data);
  const Array3d rhs = randomRhs(kind, 70);
  Array3d xa, xb;
  const MgpcgStats sa = a.solve(rhs, xa), sb = b.solve(rhs, xb);
  EXPECT_EQ(sa.iterations, sb.iterations);
  EXPECT_EQ(xa.data, xb.data);
}

TEST(MgpcgFreeSurface, BitIdenticalAtOneAndTwoThreads) {
  const Array3f phi = poolAndBlobPhi(40);
  const Array3u8 kind = kindsFromPhi(phi);
  const Array3d b = randomRhs(kind, 80);
  auto run = [&](int threads) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
    MgpcgSolver mg;
    mg.setup(kind, closedTank(), {}, &phi);
    Array3d x;
    mg.solve(b, x);
    return x;
  };
  EXPECT_EQ(run(1).data, run(2).data);
}

// ---- Per-face weights (variable density, closed shell faces: poisson.h FaceWeights) ----

FaceWeights constantWeights(int nx, int ny, int nz, float value) {
  FaceWeights w;
  w.x.resize(nx + 1, ny, nz, value);
  w.y.resize(nx, ny + 1, nz, value);
  w.z.resize(nx, ny, nz + 1, value);
  return w;
}

/// Face weights rhoRef / rho_f for a sphere of density rhoIn (radius r cells, centred) in a medium of
/// density rhoOut: a face is inside when its centre is. rhoRef = max(rhoIn, rhoOut), so weights are <= 1.
FaceWeights sphereDensityWeights(int n, double r, double rhoIn, double rhoOut) {
  FaceWeights w = constantWeights(n, n, n, 1.0f);
  const double ref = std::max(rhoIn, rhoOut);
  const float in = float(ref / rhoIn), out = float(ref / rhoOut);
  auto fill = [&](Array3f& a, double ox, double oy, double oz) {
    for (int k = 0; k < a.nz; ++k)
      for (int j = 0; j < a.ny; ++j)
        for (int i = 0; i < a.nx; ++i) {
          const double x = i + ox - n / 2.0, y = j + oy - n / 2.0, z = k + oz - n / 2.0;
          a(i, j, k) = x * x + y * y + z * z < r * r ? in : out;
        }
  };
  fill(w.x, 0.0, 0.5, 0.5);
  fill(w.y, 0.5, 0.0, 0.5);
  fill(w.z, 0.5, 0.5, 0.0);
  return w;
}

/// Independent reference: the weighted matrix assembled here from the kinds and weights (not through
/// poisson.h), one pinned cell per enclosed component, solved by Eigen's SimplicialLDLT; the solution is
/// then projected to mean zero per enclosed component (as the engine's solvers do). The diagonal is summed in
/// float in the engine's face order, as PoissonSystem stores it (a double sum differs by float rounding,
/// which the 1:1000 weights amplify to ~1e-7 in the solution).
Array3d directWeightedSolve(const PoissonSystem& s, const Array3u8& kind, const DomainBoundary& bc,
                            const FaceWeights& w, const Array3d& b) {
  const int nx = kind.nx, ny = kind.ny, nz = kind.nz;
  std::vector<int> unknown(kind.size(), -1);
  std::vector<std::uint8_t> pinned(kind.size(), 0);
  for (int c = 0; c < s.enclosedComponentCount(); ++c) pinned[s.enclosedRuns[s.enclosedOffsets[std::size_t(c)]].begin] = 1;
  std::vector<std::size_t> cells;
  for (std::size_t c = 0; c < kind.size(); ++c)
    if (kind.data[c] == kF && !pinned[c]) { unknown[c] = int(cells.size()); cells.push_back(c); }
  std::vector<Eigen::Triplet<double>> t;
  Eigen::VectorXd rhs(Eigen::Index(cells.size()));
  Array3d pb = b;
  for (std::size_t c = 0; c < pb.size(); ++c) if (kind.data[c] != kF) pb.data[c] = 0.0;
  removeEnclosedMeans(s, pb.ptr());
  for (std::size_t u = 0; u < cells.size(); ++u) {
    const std::size_t c = cells[u];
    const int i = int(c % nx), j = int((c / nx) % ny), k = int(c / (std::size_t(nx) * ny));
    const int di[6] = {-1, 1, 0, 0, 0, 0}, dj[6] = {0, 0, -1, 1, 0, 0}, dk[6] = {0, 0, 0, 0, -1, 1};
    const float wf[6] = {w.x(i, j, k), w.x(i + 1, j, k), w.y(i, j, k), w.y(i, j + 1, k), w.z(i, j, k), w.z(i, j, k + 1)};
    float d = 0.0f;
    for (int f = 0; f < 6; ++f) {
      if (wf[f] == 0.0f) continue;
      const int a = i + di[f], bb = j + dj[f], cc = k + dk[f];
      if (a < 0 || a >= nx || bb < 0 || bb >= ny || cc < 0 || cc >= nz) {
        if (bc[std::size_t(f)] == BoundaryKind::Open) d += wf[f];
        continue;
      }
      const std::size_t m = kind.index(a, bb, cc);
      if (kind.data[m] == kS) continue;
      d += wf[f];
      if (unknown[m] >= 0) t.emplace_back(int(u), unknown[m], -double(wf[f]));
    }
    t.emplace_back(int(u), int(u), double(d));
    rhs[Eigen::Index(u)] = pb.data[c];
  }
  Eigen::SparseMatrix<double> A(Eigen::Index(cells.size()), Eigen::Index(cells.size()));
  A.setFromTriplets(t.begin(), t.end());
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(A);
  EXPECT_EQ(ldlt.info(), Eigen::Success);
  const Eigen::VectorXd sol = ldlt.solve(rhs);
  Array3d x;
  x.resize(nx, ny, nz, 0.0);
  for (std::size_t u = 0; u < cells.size(); ++u) x.data[cells[u]] = sol[Eigen::Index(u)];
  removeEnclosedMeans(s, x.ptr());
  return x;
}

/// Mixed weights on a 20 x 18 x 16 grid: a Solid sphere, an Air layer on top, an Open XMin side, weights
/// spanning 1:1000 and a few closed faces.
struct MixedCase {
  Array3u8 kind;
  DomainBoundary bc;
  FaceWeights w;
};
MixedCase mixedCase() {
  MixedCase m;
  m.kind = sphereKinds(20, 18, 16, 4.0);
  for (int k = 0; k < 16; ++k)
    for (int i = 0; i < 20; ++i) m.kind(i, 17, k) = kA;
  m.bc.fill(BoundaryKind::Wall);
  m.bc[int(Side::XMin)] = BoundaryKind::Open;
  m.w = constantWeights(20, 18, 16, 1.0f);
  std::mt19937 gen(12);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (Array3f* a : {&m.w.x, &m.w.y, &m.w.z})
    for (float& v : a->data) {
      const double r = u(gen);
      v = r < 0.03 ? 0.0f : (r < 0.3 ? 1e-3f * float(1.0 + r) : float(0.5 + r));
    }
  return m;
}

TEST(MgpcgWeighted, AgreesWithAnIndependentDirectSolve) {
  const MixedCase m = mixedCase();
  MgpcgSolver mg;
  MgpcgOptions o;
  o.tolerance = 1e-10;
  mg.setup(m.kind, m.bc, o, nullptr, kGhostFluidThetaMin, &m.w);
  ASSERT_TRUE(mg.system().weighted);
  const Array3d b = randomRhs(m.kind, 13);
  Array3d x;
  const MgpcgStats st = mg.solve(b, x);
  std::printf("[mgpcg] mixed weights 20x18x16: %d iterations to 1e-10, %d enclosed components\n", st.iterations,
              mg.system().enclosedComponentCount());
  ASSERT_TRUE(st.converged);
  const Array3d xe = directWeightedSolve(mg.system(), m.kind, m.bc, m.w, b);
  EXPECT_LT(relativeDifference(x, xe), 1e-6);
  // The engine's own direct path (CHOLMOD, assemblePoissonMatrix with weights) gives the same.
  CholmodPoissonSolver ch;
  ch.setup(mg.system());
  Array3d xd;
  ch.solve(b, xd);
  EXPECT_LT(relativeDifference(xd, xe), 1e-9);
  EXPECT_LT(trueRelativeResidual(mg.system(), b, xd), 1e-10);
}

TEST(MgpcgWeighted, PreconditionerIsSymmetricWithWeights) {
  const MixedCase m = mixedCase();
  MgpcgSolver mg;
  mg.setup(m.kind, m.bc, {}, nullptr, kGhostFluidThetaMin, &m.w);
  expectSymmetricPositivePreconditioner(mg, m.kind, 91, 92);
}

TEST(MgpcgWeighted, DensityRatiosConvergeInFewIterations) {
  // Variable-density Poisson of solid-fluid coupling: all cells carry unknowns, face weights rho_ref / rho_f.
  // A sphere (radius n/5) of density 1000 in air of density 1, and ice (917) in water (1000). Walls, Open top.
  struct Case { const char* name; double rhoIn, rhoOut; int n; int bound; };
  // Measured: 5 / 7 / 8 (1000 in 1), 9 / 10 / 11 (1 in 1000), 6 / 7 (917 in 1000) at 32^3 / 64^3 / 128^3;
  // without the band smoothing around the jump 11 / 12 / 15, 14 / 16 / 19 and 7 / 7; with coarse weights
  // from the even fine faces alone (no full weighting, no band) 26 / 24 / 32 and 28 / 37.
  const Case cases[] = {{"1000 in 1", 1000.0, 1.0, 32, 9},     {"1000 in 1", 1000.0, 1.0, 64, 10},
                        {"1000 in 1", 1000.0, 1.0, 128, 12},   {"1 in 1000", 1.0, 1000.0, 32, 12},
                        {"1 in 1000", 1.0, 1000.0, 64, 13},    {"1 in 1000", 1.0, 1000.0, 128, 15},
                        {"917 in 1000", 917.0, 1000.0, 32, 9}, {"917 in 1000", 917.0, 1000.0, 64, 9}};
  for (const Case& c : cases) {
    Array3u8 kind;
    kind.resize(c.n, c.n, c.n, kF);
    const FaceWeights w = sphereDensityWeights(c.n, c.n / 5.0, c.rhoIn, c.rhoOut);
    MgpcgSolver mg;
    mg.setup(kind, wallsOpenTop(), {}, nullptr, kGhostFluidThetaMin, &w);
    const Array3d b = randomRhs(kind, 100 + unsigned(c.n));
    Array3d x;
    const MgpcgStats st = mg.solve(b, x);
    std::printf("[mgpcg] density %s, %d^3: %d iterations, residual %.2e\n", c.name, c.n, st.iterations,
                st.relativeResidual);
    EXPECT_TRUE(st.converged) << c.name << " " << c.n;
    EXPECT_LE(st.iterations, c.bound) << c.name << " " << c.n;
    EXPECT_LT(trueRelativeResidual(mg.system(), b, x), 1e-6) << c.name << " " << c.n;
  }
}

TEST(MgpcgWeighted, UnitWeightsAreBitIdenticalToTheUnitPath) {
  // Unit weights coarsen to unit weights, and the weighted kernels do the unit kernels' operations in the
  // same order. Even sizes, and odd ones, where a coarse face on the far side covers 2 or 1 fine faces (a
  // fixed 1/4 there once halved them, which made the far layer of every coarse level a density jump).
  for (const std::array<int, 3> n : {std::array<int, 3>{40, 32, 24}, std::array<int, 3>{41, 33, 25}}) {
    const Array3u8 kind = sphereKinds(n[0], n[1], n[2], 6.0);
    const FaceWeights w = constantWeights(n[0], n[1], n[2], 1.0f);
    const Array3d b = randomRhs(kind, 17);
    MgpcgSolver unit, weighted;
    unit.setup(kind, wallsOpenTop());
    weighted.setup(kind, wallsOpenTop(), {}, nullptr, kGhostFluidThetaMin, &w);
    ASSERT_TRUE(weighted.system().weighted);
    ASSERT_EQ(unit.levelCount(), weighted.levelCount());
    Array3d xu, xw;
    const MgpcgStats su = unit.solve(b, xu), sw = weighted.solve(b, xw);
    EXPECT_EQ(su.iterations, sw.iterations) << n[0];
    EXPECT_EQ(su.relativeResidual, sw.relativeResidual) << n[0];
    EXPECT_EQ(std::memcmp(xu.ptr(), xw.ptr(), xu.size() * sizeof(double)), 0) << n[0];
  }
  MgpcgSolver unit, weighted;
  Array3d xu, xw;
  // Also with the ghost-fluid diagonal on the finest level.
  const Array3f phi = damBreakPhi(32);
  const Array3u8 lk = kindsFromPhi(phi);
  const FaceWeights w32 = constantWeights(32, 32, 32, 1.0f);
  unit.setup(lk, closedTank(), {}, &phi);
  weighted.setup(lk, closedTank(), {}, &phi, kGhostFluidThetaMin, &w32);
  const Array3d b2 = randomRhs(lk, 18);
  unit.solve(b2, xu);
  weighted.solve(b2, xw);
  EXPECT_EQ(std::memcmp(xu.ptr(), xw.ptr(), xu.size() * sizeof(double)), 0);
}

TEST(MgpcgWeighted, ClosedSheetSplitsTheBoxAndIsolatesASource) {
  // A closed box, all Fluid, cut by a plane of zero-weight x-faces: two enclosed components. A source on the
  // left leaves the right side's solution 0. The plane on an even face (a coarse face) and on an odd one
  // (inside a coarse cell: the coarse levels do not see it, the preconditioner couples the two sides).
  const int n = 32;
  for (const int cut : {16, 13}) {
    Array3u8 kind;
    kind.resize(n, n, n, kF);
    FaceWeights w = constantWeights(n, n, n, 1.0f);
    for (int k = 0; k < n; ++k)
      for (int j = 0; j < n; ++j) w.x(cut, j, k) = 0.0f;
    MgpcgSolver mg;
    MgpcgOptions o;
    o.tolerance = 1e-10;  // the right side's error is of the order of the tolerance times the left's size
    mg.setup(kind, closedTank(), o, nullptr, kGhostFluidThetaMin, &w);
    ASSERT_EQ(mg.system().enclosedComponentCount(), 2);
    Array3d b = randomRhs(kind, 30 + unsigned(cut));
    for (int k = 0; k < n; ++k)
      for (int j = 0; j < n; ++j)
        for (int i = cut; i < n; ++i) b(i, j, k) = 0.0;
    Array3d x;
    const MgpcgStats st = mg.solve(b, x);
    double left = 0.0, right = 0.0;
    for (int k = 0; k < n; ++k)
      for (int j = 0; j < n; ++j)
        for (int i = 0; i < n; ++i) (i < cut ? left : right) = std::max(i < cut ? left : right, std::fabs(x(i, j, k)));
    std::printf("[mgpcg] closed sheet at x-face %d: %d iterations, max |x| left %.3e right %.3e\n", cut, st.iterations,
                left, right);
    EXPECT_TRUE(st.converged) << cut;
    EXPECT_LE(st.iterations, 14) << cut;  // measured 10 and 10 (12 and 18 before the closed faces were in the transfers)
    EXPECT_LT(trueRelativeResidual(mg.system(), b, x), 1e-10) << cut;
    EXPECT_GT(left, 0.1);
    EXPECT_LT(right, 1e-8 * left) << cut;
  }
}

TEST(MgpcgWeighted, ASheetInsideCoarseCellsConvergesAsFastAsNoSheet) {
  // Closed z-faces on an odd face (inside the coarse cells of every level) in a box open on five sides: a
  // square (a cloth sheet: Fig. 1's, scaled down) and a sheet across the whole box below a gap at the top.
  // Averaged away on the coarse levels, the sheet leaves them coupling its two sides, and the trilinear
  // transfers interpolate across it: the coarse correction is wrong on both sides. With the closed faces in
  // the transfers (MgpcgOptions::closedFaceTransfers) the iterations are those without a sheet. Measured at
  // 121 x 193 x 121 with Fig. 1's 73 x 72 sheet on z-face 61 (a smooth right-hand side): 17 -> 9, across
  // the box 25 -> 9, no sheet 9 (2026-12-25). Here: 10 -> 8 and 13 -> 8, no sheet 8; the boundary band then
  // saves 1-2 iterations where it saved 5-9.
  const int nx = 49, ny = 65, nz = 49;
  Array3u8 kind;
  kind.resize(nx, ny, nz, kF);
  const DomainBoundary bc{BoundaryKind::Open, BoundaryKind::Open, BoundaryKind::Wall,
                          BoundaryKind::Open, BoundaryKind::Open, BoundaryKind::Open};
  const Array3d b = randomRhs(kind, 77);
  auto solve = [&](int sheet, bool transfers, int sweeps) {
    FaceWeights w = constantWeights(nx, ny, nz, 1.0f);
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        const bool square = i >= 12 && i < 37 && j >= 20 && j < 45, across = j < 50;
        if ((sheet == 1 && square) || (sheet == 2 && across)) w.z(i, j, 25) = 0.0f;
      }
    MgpcgOptions o;
    o.bandSweeps = sweeps;
    o.closedFaceTransfers = transfers;
    MgpcgSolver mg;
    mg.setup(kind, bc, o, nullptr, kGhostFluidThetaMin, &w);
    Array3d x;
    const MgpcgStats st = mg.solve(b, x);
    std::printf("[mgpcg] sheet %d, closed faces in the transfers %d, band sweeps %d: %d iterations, residual %.2e\n",
                sheet, int(transfers), sweeps, st.iterations, st.relativeResidual);
    EXPECT_TRUE(st.converged) << sheet << transfers << sweeps;
    EXPECT_LT(trueRelativeResidual(mg.system(), b, x), 1e-6) << sheet << transfers << sweeps;
    // Still a symmetric positive definite preconditioner.
    if (transfers && sweeps) expectSymmetricPositivePreconditioner(mg, kind, 78, 79);
    return st.iterations;
  };
  const int none = solve(0, true, 4);
  for (const int sheet : {1, 2}) {
    const int before = solve(sheet, false, 4), bare = solve(sheet, false, 0);
    const int now = solve(sheet, true, 4), nowBare = solve(sheet, true, 0);
    EXPECT_LE(now, none + 1) << sheet;
    EXPECT_LE(nowBare, none + 2) << sheet;
    EXPECT_LE(now + 2, before) << sheet;  // measured 8 against 10 (square) and 13 (across)
    EXPECT_LT(before, bare) << sheet;
  }
}

TEST(Mgpcg, AThinSolidWallInsideCoarseCellsConvergesAsFastAsNoWall) {
  // A wall of Solid cells one or two cells thick across the box below a gap at the top, on odd layers (a
  // divider, a table's top): the coarse levels (a coarse cell is Fluid if any child is) lose it as they
  // lost a sheet, unless its cells' faces enter the coarsening and the transfers as closed faces. Measured
  // at 121 x 193 x 121 (one layer at z = 61, a smooth right-hand side): 27 -> 9, no wall 9 (2026-12-25).
  const int nx = 49, ny = 65, nz = 49;
  const DomainBoundary bc{BoundaryKind::Open, BoundaryKind::Open, BoundaryKind::Wall,
                          BoundaryKind::Open, BoundaryKind::Open, BoundaryKind::Open};
  Array3u8 open;
  open.resize(nx, ny, nz, kF);
  const Array3d b = randomRhs(open, 81);
  auto solve = [&](int thickness, bool transfers) {
    Array3u8 kind = open;
    for (int k = 25; k < 25 + thickness; ++k)
      for (int j = 0; j < 50; ++j)
        for (int i = 0; i < nx; ++i) kind(i, j, k) = kS;
    Array3d rhs = b;
    for (std::size_t c = 0; c < rhs.size(); ++c) if (kind.data[c] != kF) rhs.data[c] = 0.0;
    MgpcgOptions o;
    o.closedFaceTransfers = transfers;
    MgpcgSolver mg;
    mg.setup(kind, bc, o);
    Array3d x;
    const MgpcgStats st = mg.solve(rhs, x);
    std::printf("[mgpcg] solid wall %d cells thick, closed faces in the transfers %d: %d iterations, residual %.2e\n",
                thickness, int(transfers), st.iterations, st.relativeResidual);
    EXPECT_TRUE(st.converged) << thickness << transfers;
    EXPECT_LT(trueRelativeResidual(mg.system(), rhs, x), 1e-6) << thickness << transfers;
    if (transfers && thickness == 1) expectSymmetricPositivePreconditioner(mg, kind, 82, 83);
    return st.iterations;
  };
  const int none = solve(0, true);
  for (const int thickness : {1, 2}) {
    const int before = solve(thickness, false), now = solve(thickness, true);
    EXPECT_LE(now, none + 1) << thickness;
    EXPECT_LE(now + 3, before) << thickness;
  }
}

TEST(Mgpcg, ASolverSetUpAgainForAMovingSolidMatchesAFreshOne) {
  // setup() keeps its buffers between patterns and rewrites only the rows of the Solid cells' closed-face
  // weights that a Solid cell or a weight touches now or touched before: a ball moving through the box,
  // gone, back, and beside a weighted sheet must give what a fresh solver gives, bit for bit.
  const int nx = 36, ny = 40, nz = 32;
  const DomainBoundary bc = wallsOpenTop();
  MgpcgSolver reused;
  const int centres[5][3] = {{10, 12, 9}, {14, 20, 15}, {-1, -1, -1}, {24, 26, 20}, {12, 28, 22}};
  for (int step = 0; step < 5; ++step) {
    Array3u8 kind;
    kind.resize(nx, ny, nz, kF);
    const int* c = centres[step];
    if (c[0] >= 0)
      for (int k = 0; k < nz; ++k)
        for (int j = 0; j < ny; ++j)
          for (int i = 0; i < nx; ++i) {
            const double dx = i - c[0], dy = j - c[1], dz = k - c[2];
            if (dx * dx + dy * dy + dz * dz < 36.0) kind(i, j, k) = kS;
          }
    // The last two steps: a closed sheet at z = 7 under part of the box, and a light patch beside it.
    FaceWeights w = constantWeights(nx, ny, nz, 1.0f);
    const bool weighted = step >= 3;
    if (weighted)
      for (int j = 4; j < 30; ++j)
        for (int i = 3; i < 20; ++i) {
          w.z(i, j, 7) = 0.0f;
          w.x(i + 10, j, 3) = 0.25f;
        }
    const Array3d b = randomRhs(kind, 300 + unsigned(step));
    MgpcgSolver fresh;
    fresh.setup(kind, bc, {}, nullptr, kGhostFluidThetaMin, weighted ? &w : nullptr);
    reused.setup(kind, bc, {}, nullptr, kGhostFluidThetaMin, weighted ? &w : nullptr);
    Array3d xf, xr;
    const MgpcgStats sf = fresh.solve(b, xf), sr = reused.solve(b, xr);
    EXPECT_TRUE(sf.converged) << step;
    EXPECT_EQ(sf.iterations, sr.iterations) << step;
    EXPECT_EQ(std::memcmp(xf.ptr(), xr.ptr(), xf.size() * sizeof(double)), 0) << "step " << step;
  }
}

TEST(MgpcgWeighted, BitIdenticalAtOneAndTwoThreads) {
  const int n = 40;
  Array3u8 kind = sphereKinds(n, n, n, 5.0);
  const FaceWeights w = sphereDensityWeights(n, n / 4.0, 1000.0, 1.0);
  const Array3d b = randomRhs(kind, 120);
  auto run = [&](int threads, MgpcgStats& st) {
    tbb::task_arena arena(threads);
    Array3d x;
    arena.execute([&] {
      MgpcgSolver mg;
      mg.setup(kind, wallsOpenTop(), {}, nullptr, kGhostFluidThetaMin, &w);
      st = mg.solve(b, x);
    });
    return x;
  };
  MgpcgStats s1, s2;
  const Array3d x1 = run(1, s1), x2 = run(2, s2);
  EXPECT_EQ(s1.iterations, s2.iterations);
  EXPECT_EQ(x1.data, x2.data);
}

}  // namespace
}  // namespace mb

namespace mb {
namespace {

// The low-rank term of the variational rigid coupling: with J^T C J added (here two random dense-ish
// 6-column blocks on a band of cells around the sphere, C symmetric positive definite), the solution
// satisfies (A + sum J^T C J) x = b to the tolerance, checked independently, takes about a rank's worth
// more iterations than A alone, and is not A's solution.
TEST(Mgpcg, LowRankTermIsPartOfTheOperator) {
  const int n = 32;
  const Array3u8 kind = sphereKinds(n, n, n, n / 6.0);
  const DomainBoundary bc = wallsOpenTop();
  const Array3d b = randomRhs(kind, 11);
  std::mt19937 gen(5);
  std::uniform_real_distribution<double> d(-1.0, 1.0);
  std::vector<LowRankTerm> terms(2);
  for (LowRankTerm& t : terms) {
    for (std::uint32_t c = 0; c < kind.size(); c += 7) {
      t.cells.push_back(c);
      std::array<double, 6> j;
      for (double& v : j) v = d(gen);
      t.J.push_back(j);
    }
    Eigen::Matrix<double, 6, 6> G = Eigen::Matrix<double, 6, 6>::Random();
    const Eigen::Matrix<double, 6, 6> C = 0.01 * (G * G.transpose() + Eigen::Matrix<double, 6, 6>::Identity());
    for (int r = 0; r < 6; ++r)
      for (int c = 0; c < 6; ++c) t.C[std::size_t(6 * r + c)] = C(r, c);
  }
  MgpcgSolver plain, coupled;
  plain.setup(kind, bc);
  coupled.setup(kind, bc);
  coupled.setLowRank(terms);
  Array3d x0, x;
  const MgpcgStats s0 = plain.solve(b, x0);
  const MgpcgStats st = coupled.solve(b, x);
  ASSERT_TRUE(s0.converged);
  ASSERT_TRUE(st.converged);
  // Independent residual: A x by applyPoisson, the terms by hand over Fluid cells.
  Array3d ax;
  ax.resize(n, n, n, 0.0);
  applyPoisson(coupled.system(), x.ptr(), ax.ptr());
  for (const LowRankTerm& t : terms) {
    double a[6] = {0, 0, 0, 0, 0, 0};
    for (std::size_t c = 0; c < t.cells.size(); ++c)
      if (kind.data[t.cells[c]] == kF)
        for (int k = 0; k < 6; ++k) a[k] += t.J[c][std::size_t(k)] * x.data[t.cells[c]];
    for (std::size_t c = 0; c < t.cells.size(); ++c) {
      if (kind.data[t.cells[c]] != kF) continue;
      for (int r = 0; r < 6; ++r)
        for (int k = 0; k < 6; ++k) ax.data[t.cells[c]] += t.J[c][std::size_t(r)] * t.C[std::size_t(6 * r + k)] * a[k];
    }
  }
  double rr = 0, bb = 0;
  for (std::size_t c = 0; c < b.size(); ++c) {
    if (kind.data[c] != kF) continue;
    rr += (b.data[c] - ax.data[c]) * (b.data[c] - ax.data[c]);
    bb += b.data[c] * b.data[c];
  }
  std::printf("low-rank term: %d iterations (A alone %d), relative residual %.2e, solution differs from A's by %.2e\n",
              st.iterations, s0.iterations, std::sqrt(rr / bb), relativeDifference(x, x0));
  EXPECT_LT(std::sqrt(rr / bb), 1e-6);
  // Measured 23 against 7: the V-cycle does not see the rank-12 addition, which CG resolves in about a
  // rank's worth of extra iterations (a rigid body's term has rank 6, and its columns are far smoother).
  EXPECT_LE(st.iterations, s0.iterations + 24);
  EXPECT_GT(relativeDifference(x, x0), 1e-3);
  // A new setup drops the terms.
  coupled.setup(kind, bc);
  Array3d x1;
  coupled.solve(b, x1);
  EXPECT_LT(relativeDifference(x1, x0), 1e-12);
}

}  // namespace
}  // namespace mb

namespace mb {
namespace {

// An enclosed component that a low-rank term reaches is no longer singular: a closed box (every side a
// wall) split in two by a closed sheet of faces, each half one enclosed component, and one term whose
// column sums differ on the two halves (a sheet that moves changes both volumes, one by as much as the
// other: J e_top = -J e_bottom). The null space left is the constant over both halves; the solve must
// reach the true residual of the compatible problem, and the two halves' means must differ as the term
// says (with A alone each mean is zero).
TEST(Mgpcg, LowRankTermCouplesEnclosedPockets) {
  const int n = 16;
  Array3u8 kind;
  kind.resize(n, n, n, kF);
  DomainBoundary bc;
  bc.fill(BoundaryKind::Wall);
  FaceWeights fw;
  fw.x.resize(n + 1, n, n, 1.0f);
  fw.y.resize(n, n + 1, n, 1.0f);
  fw.z.resize(n, n, n + 1, 1.0f);
  for (int k = 0; k < n; ++k)
    for (int i = 0; i < n; ++i) fw.y(i, n / 2, k) = 0.0f;  // the sheet: closed faces at j = n / 2
  LowRankTerm t;
  for (int k = 0; k < n; ++k)
    for (int i = 0; i < n; ++i) {
      // A rigid piston: flux w out of the cell below each closed face, -w out of the one above.
      t.cells.push_back(std::uint32_t(i + n * ((n / 2 - 1) + n * k)));
      t.J.push_back({0, 1.0, 0, 0, 0, 0});
      t.cells.push_back(std::uint32_t(i + n * ((n / 2) + n * k)));
      t.J.push_back({0, -1.0, 0, 0, 0, 0});
    }
  t.C[7] = 1e-3;
  const Array3d b = randomRhs(kind, 3);
  MgpcgSolver mg;
  mg.setup(kind, bc, {}, nullptr, kGhostFluidThetaMin, &fw);
  ASSERT_EQ(mg.system().enclosedComponentCount(), 2);
  mg.setLowRank({t});
  Array3d x;
  const MgpcgStats st = mg.solve(b, x);
  // Independent residual of the compatible problem: b less its mean over the whole box (the null space).
  Array3d ax;
  ax.resize(n, n, n, 0.0);
  applyPoisson(mg.system(), x.ptr(), ax.ptr());
  double a = 0;
  for (std::size_t c = 0; c < t.cells.size(); ++c) a += t.J[c][1] * x.data[t.cells[c]];
  for (std::size_t c = 0; c < t.cells.size(); ++c) ax.data[t.cells[c]] += t.J[c][1] * t.C[7] * a;
  double mean = 0;
  for (std::size_t c = 0; c < b.size(); ++c) mean += b.data[c];
  mean /= double(b.size());
  double rr = 0, bb = 0, below = 0, above = 0;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const std::size_t c = std::size_t(i) + std::size_t(n) * (std::size_t(j) + std::size_t(n) * std::size_t(k));
        rr += (b.data[c] - mean - ax.data[c]) * (b.data[c] - mean - ax.data[c]);
        bb += (b.data[c] - mean) * (b.data[c] - mean);
        (j < n / 2 ? below : above) += x.data[c];
      }
  std::printf("pockets coupled by a piston: %d iterations, residual %.2e, mean pressure below %.4g, above %.4g\n", st.iterations,
              std::sqrt(rr / bb), below / (n * n * n / 2), above / (n * n * n / 2));
  EXPECT_TRUE(st.converged);
  EXPECT_LT(std::sqrt(rr / bb), 1e-6);
  EXPECT_GT(std::abs(below - above), 1e-3 * std::abs(below + above) + 1e-9);
}

}  // namespace
}  // namespace mb
