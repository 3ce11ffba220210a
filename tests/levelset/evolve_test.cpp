// Checks of level-set evolution: HJ-WENO5 + TVD-RK3 advection converges at high order on a smooth field
// and keeps Zalesak's slotted disk (area, slot); motion in the normal direction moves a sphere's radius by
// V t; PDE reinitialization keeps the zero isocontour within 0.1 dx and makes a distance; every tool is
// bit-identical at 1 and 2 threads.
#include "tests/support/grid_fill.h"
#include "engine/levelset/evolve.h"
#include "engine/levelset/geometry.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>

#include "engine/levelset/reinit.h"
#include "engine/levelset/shape.h"

namespace mb {
namespace {

using test::fill;
using test::fillMac;

// ---------------------------------------------------------------------------------------------------------
// WENO5 convergence: a Gaussian translated diagonally in a plane of the unit square, L1 error at two
// resolutions. Fixed CFL, so the error is O(dx^5) + O(dt^3); the measured order must be >= 3.

double translatedGaussianError(int n, int plane) {
  GridShape g;
  g.nx = n; g.ny = plane == 0 ? n : 1; g.nz = plane == 0 ? 1 : n;
  g.dx = 1.0 / n;
  const Vec3d vel = plane == 0 ? Vec3d(1.0, 0.6, 0.0) : Vec3d(0.6, 0.0, 1.0);
  const Vec3d c0 = plane == 0 ? Vec3d(0.38, 0.42, 0.5 / n) : Vec3d(0.42, 0.5 / n, 0.38);
  const double sigma = 0.07, T = 0.2;
  auto gauss = [&](const Vec3d& c, const Vec3d& p) {
    Vec3d d = p - c;
    if (plane == 0) d.z() = 0; else d.y() = 0;
    return std::exp(-d.squaredNorm() / (2 * sigma * sigma));
  };
  Array3f phi, u, v, w;
  fill(g, phi, [&](const Vec3d& p) { return gauss(c0, p); });
  fillMac(g, u, v, w, [&](const Vec3d&) { return vel; });
  LevelSetWorkspace ws;
  for (int s = 0; s < 4; ++s) advectLevelSet(g, u, v, w, T / 4, phi, ws, 0.5);
  const Vec3d c1 = c0 + T * vel;
  double err = 0;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) err += std::abs(phi(i, j, k) - gauss(c1, g.cellCenter(i, j, k)));
  return err / double(g.cellCount());
}

TEST(LevelSetAdvection, Weno5Rk3ConvergesAtLeastThirdOrder) {
  for (int plane = 0; plane < 2; ++plane) {
    const double e1 = translatedGaussianError(50, plane), e2 = translatedGaussianError(100, plane);
    const double order = std::log2(e1 / e2);
    std::printf("[weno5] plane %s: L1 error %.3e (50) %.3e (100), order %.2f\n", plane == 0 ? "xy" : "xz", e1, e2,
                order);
    EXPECT_GE(order, 3.0);
    EXPECT_LT(e2, 1e-4);  // the fine error itself is small (the Gaussian has amplitude 1)
  }
}

// ---------------------------------------------------------------------------------------------------------
// Zalesak's slotted disk (Zalesak 1979; Enright, Fedkiw, Ferziger, Mitchell 2002 section 5.1) on a
// 100 x 100 x 3 slab: disk of radius 15 centred at (50, 75), slot 5 wide and 25 long, rigid rotation
// about (50, 50) with period 628, one full revolution, plain level set (no reinitialization, no particles).

ShapeDef slottedDisk() {
  ShapeDef disk;
  disk.kind = ShapeKind::Cylinder;
  disk.center = Vec3d(50, 75, 1.5);
  disk.axis = Vec3d::UnitZ();
  disk.radius = 15;
  disk.halfHeight = 100;
  ShapeDef slot;
  slot.kind = ShapeKind::Box;
  slot.center = Vec3d(50, 60 + 12.5 - 0.5 * 2.5, 1.5);  // x in [47.5, 52.5], y in [57.5, 85]
  slot.halfExtents = Vec3d(2.5, 13.75, 200);
  ShapeDef s;
  s.kind = ShapeKind::Difference;
  s.children = {disk, slot};
  return s;
}

/// Area inside phi on the middle slice, with a linear sub-cell fraction clamp(1/2 - phi/dx, 0, 1).
double sliceArea(const Array3f& phi, double dx, int k) {
  double a = 0;
  for (int j = 0; j < phi.ny; ++j)
    for (int i = 0; i < phi.nx; ++i) a += std::clamp(0.5 - phi(i, j, k) / dx, 0.0, 1.0);
  return a * dx * dx;
}

TEST(LevelSetAdvection, ZalesakDiskAfterOneRevolution) {
  GridShape g;
  g.nx = g.ny = 100; g.nz = 3; g.dx = 1.0;
  const ShapeDef disk = slottedDisk();
  Array3f phi, u, v, w;
  fill(g, phi, [&](const Vec3d& p) { return signedDistance(disk, p); });
  ReinitWorkspace rws;
  reinitialize(g, phi, 100, rws, 10);  // the CSG bound is not a distance at the slot corners
  const Array3f phi0 = phi;
  const double omega = 2 * std::numbers::pi / 628.0;
  fillMac(g, u, v, w, [&](const Vec3d& p) { return Vec3d(-omega * (p.y() - 50), omega * (p.x() - 50), 0); });
  LevelSetWorkspace ws;
  int substeps = 0;
  for (int f = 0; f < 50; ++f) substeps += advectLevelSet(g, u, v, w, 628.0 / 50, phi, ws, 0.5);

  const double a0 = sliceArea(phi0, g.dx, 1), a1 = sliceArea(phi, g.dx, 1);
  const double change = (a1 - a0) / a0;
  // Cells whose side changed (symmetric difference of the inside), and the open cells of the slot.
  int flipped = 0, slotOpen0 = 0, slotOpen1 = 0;
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      if ((phi0(i, j, 1) < 0) != (phi(i, j, 1) < 0)) ++flipped;
      const Vec3d c = g.cellCenter(i, j, 1);
      if (std::abs(c.x() - 50) < 2.5 && c.y() > 62 && c.y() < 84) {
        slotOpen0 += phi0(i, j, 1) > 0;
        slotOpen1 += phi(i, j, 1) > 0;
      }
    }
  std::printf("[zalesak] %d substeps, area %.1f -> %.1f (change %+.2f%%), %d cells flipped, slot cells open "
              "%d -> %d\n", substeps, a0, a1, 100 * change, flipped, slotOpen0, slotOpen1);
  // Measured: -0.96% area, 34 cells flipped, 88 -> 88 slot cells open; the bounds leave room for compiler
  // and platform differences. The particle level set (later) should beat these figures.
  EXPECT_LT(std::abs(change), 0.03);
  EXPECT_LT(flipped, 100);
  EXPECT_GE(4 * slotOpen1, 3 * slotOpen0);  // the slot survives: at least 3/4 of its cells stay outside
  // The slab stays a slab: the three z-slices are identical.
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      ASSERT_EQ(phi(i, j, 0), phi(i, j, 1));
      ASSERT_EQ(phi(i, j, 2), phi(i, j, 1));
    }
}

// ---------------------------------------------------------------------------------------------------------
// Motion in the normal direction: a sphere of radius R0 grows (or shrinks) to R0 + V t.

/// Mean radius of the zero isocontour estimated at the cells next to it: r_cell - phi for distance-like phi.
double interfaceRadius(const GridShape& g, const Array3f& phi, const Vec3d& c) {
  double s = 0;
  int n = 0;
  for (int k = 1; k < g.nz - 1; ++k)
    for (int j = 1; j < g.ny - 1; ++j)
      for (int i = 1; i < g.nx - 1; ++i) {
        const float p = phi(i, j, k);
        bool cross = false;
        for (int d = 0; d < 3; ++d) {
          const int di = d == 0, dj = d == 1, dk = d == 2;
          cross |= (phi(i + di, j + dj, k + dk) < 0) != (p < 0);
          cross |= (phi(i - di, j - dj, k - dk) < 0) != (p < 0);
        }
        if (!cross) continue;
        s += (g.cellCenter(i, j, k) - c).norm() - p;
        ++n;
      }
  return n ? s / n : 0;
}

TEST(LevelSetNormalSpeed, SphereRadiusMovesByVt) {
  GridShape g;
  g.nx = g.ny = g.nz = 40; g.dx = 1.0 / 40;
  const Vec3d c(0.51, 0.49, 0.5);
  for (double V : {0.5, -0.5}) {
    Array3f phi;
    fill(g, phi, [&](const Vec3d& p) { return (p - c).norm() - 0.3; });
    LevelSetWorkspace ws;
    const double t = 0.16;
    const int n = evolveNormalSpeed(g, float(V), t, phi, ws, 0.5);
    const double R = interfaceRadius(g, phi, c), expect = 0.3 + V * t;
    std::printf("[normal speed] V %+.1f: %d substeps, radius %.5f, expected %.5f (error %.3f dx)\n", V, n, R, expect,
                (R - expect) / g.dx);
    EXPECT_NEAR(R, expect, 0.1 * g.dx);

    // A speed field holding the same value everywhere gives the same bits.
    Array3f phiField, speed;
    fill(g, phiField, [&](const Vec3d& p) { return (p - c).norm() - 0.3; });
    speed.resize(g.nx, g.ny, g.nz, float(V));
    evolveNormalSpeed(g, speed, t, phiField, ws, 0.5);
    EXPECT_EQ(phiField.data, phi.data);
  }
}

// ---------------------------------------------------------------------------------------------------------
// PDE reinitialization.

/// Largest movement, in cells, of the linear zero crossings of phi along the grid edges where phiRef
/// changes sign; fails (returns 1e9) if the set of sign-changing edges differs.
double maxCrossingShift(const Array3f& phiRef, const Array3f& phi) {
  double worst = 0;
  for (int k = 0; k < phi.nz; ++k)
    for (int j = 0; j < phi.ny; ++j)
      for (int i = 0; i < phi.nx; ++i)
        for (int d = 0; d < 3; ++d) {
          const int i2 = i + (d == 0), j2 = j + (d == 1), k2 = k + (d == 2);
          if (i2 >= phi.nx || j2 >= phi.ny || k2 >= phi.nz) continue;
          const double a0 = phiRef(i, j, k), b0 = phiRef(i2, j2, k2), a = phi(i, j, k), b = phi(i2, j2, k2);
          const bool cross0 = (a0 < 0) != (b0 < 0), cross = (a < 0) != (b < 0);
          if (cross0 != cross) return 1e9;
          if (!cross0) continue;
          worst = std::max(worst, std::abs(a0 / (a0 - b0) - a / (a - b)));
        }
  return worst;
}

TEST(LevelSetPdeReinit, DistortedSphereKeepsItsInterfaceAndBecomesADistance) {
  GridShape g;
  g.nx = g.ny = g.nz = 40; g.dx = 0.05;
  g.origin = Vec3d(-1.0, 0.5, 2.0);
  const Vec3d c = g.origin + Vec3d(1.0, 1.02, 0.98);
  const double R = 0.55;
  auto sd = [&](const Vec3d& p) { return (p - c).norm() - R; };
  Array3f phi;
  // |grad phi| ranges over [0.5, 1.5] along x near the sphere and grows smoothly away from it (2x at
  // half a radius).
  fill(g, phi, [&](const Vec3d& p) { return sd(p) * (1 + 0.5 * (p.x() - c.x())) * (1 + 4 * sd(p) * sd(p)); });
  const Array3f phi0 = phi;
  LevelSetWorkspace ws;
  PdeReinitOptions opt;
  opt.bandCells = 5;
  const int iters = reinitializePde(g, phi, ws, opt);
  const double shift = maxCrossingShift(phi0, phi);
  double errBand = 0, errNear = 0, gradDev = 0;
  for (int k = 2; k < g.nz - 2; ++k)
    for (int j = 2; j < g.ny - 2; ++j)
      for (int i = 2; i < g.nx - 2; ++i) {
        const double d = sd(g.cellCenter(i, j, k));
        if (std::abs(d) < 4 * g.dx) errBand = std::max(errBand, std::abs(phi(i, j, k) - d));
        if (std::abs(d) < 1.5 * g.dx) errNear = std::max(errNear, std::abs(phi(i, j, k) - d));
        if (std::abs(d) > 1.5 * g.dx && std::abs(d) < 4 * g.dx)
          gradDev = std::max(gradDev, std::abs(levelSetGradient(phi, g.dx, i, j, k).norm() - 1.0));
      }
  std::printf("[pde reinit] %d iterations: crossing shift %.4f dx, |phi - d| <= %.3f dx within 1.5 dx, %.3f dx "
              "within 4 dx, max ||grad phi| - 1| %.3f\n", iters, shift, errNear / g.dx, errBand / g.dx, gradDev);
  EXPECT_LT(shift, 0.1);
  EXPECT_LT(errNear, 0.1 * g.dx);
  EXPECT_LT(errBand, 0.25 * g.dx);
  EXPECT_LT(gradDev, 0.1);
  for (float p : phi.data) ASSERT_LE(std::abs(p), float(opt.bandCells * g.dx));
}

TEST(LevelSetPdeReinit, TiltedPlaneIsReproduced) {
  GridShape g;
  g.nx = g.ny = g.nz = 24; g.dx = 0.1;
  const Vec3d n = Vec3d(1, 2, 2).normalized();
  auto d = [&](const Vec3d& p) { return n.dot(p - Vec3d(1.13, 1.2, 1.21)); };
  Array3f phi;
  fill(g, phi, [&](const Vec3d& p) { return 3.0 * d(p); });  // a distance times 3
  LevelSetWorkspace ws;
  reinitializePde(g, phi, ws);
  double err = 0;
  for (int k = 4; k < g.nz - 4; ++k)
    for (int j = 4; j < g.ny - 4; ++j)
      for (int i = 4; i < g.nx - 4; ++i) {
        const double e = d(g.cellCenter(i, j, k));
        if (std::abs(e) < 4 * g.dx) err = std::max(err, std::abs(phi(i, j, k) - e));
      }
  std::printf("[pde reinit] 3x plane: max error %.4f dx within 4 dx\n", err / g.dx);
  EXPECT_LT(err, 0.03 * g.dx);
}

// ---------------------------------------------------------------------------------------------------------
// Determinism: 1 and 2 threads give the same bits.

TEST(LevelSetEvolution, BitIdenticalAtOneAndTwoThreads) {
  GridShape g;
  g.nx = 37; g.ny = 33; g.nz = 29; g.dx = 0.03;
  const Vec3d c(0.55, 0.5, 0.45);
  Array3f phi0, u, v, w;
  fill(g, phi0, [&](const Vec3d& p) { return ((p - c).norm() - 0.3) * (1 + 0.3 * p.y()); });
  fillMac(g, u, v, w, [&](const Vec3d& p) { return Vec3d(-(p.y() - 0.5), p.x() - 0.5 + 0.2 * p.z(), 0.3); });
  auto run = [&](int threads) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
    Array3f phi = phi0;
    LevelSetWorkspace ws;
    advectLevelSet(g, u, v, w, 0.05, phi, ws);
    evolveNormalSpeed(g, 0.2f, 0.03, phi, ws);
    reinitializePde(g, phi, ws);
    return phi;
  };
  const Array3f a = run(1), b = run(2);
  EXPECT_EQ(a.data, b.data);
}

// ---------------------------------------------------------------------------------------------------------
// Band-limited advection and narrow-band reinitialization: near the interface they agree with the dense
// tools (the far values only enter through the band's clamped edge, 6 cells out), and they are
// bit-identical at 1 and 2 threads.

struct BandCase {
  GridShape g;
  Array3f phi0, u, v, w;
  BandCase() {
    g.nx = 40; g.ny = 36; g.nz = 34; g.dx = 1.0 / 40;
    const Vec3d c(0.45, 0.5, 0.42);
    // A distance clamped to the band, as the particle level set's reinitialization leaves it.
    fill(g, phi0, [&](const Vec3d& p) { return std::clamp((p - c).norm() - 0.25, -6 * g.dx, 6 * g.dx); });
    fillMac(g, u, v, w, [&](const Vec3d& p) { return Vec3d(-(p.y() - 0.5), p.x() - 0.5 + 0.2 * p.z(), 0.3); });
  }
};

TEST(LevelSetAdvectionBand, AgreesWithTheDenseAdvectionNearTheInterface) {
  const BandCase bc;
  const GridShape& g = bc.g;
  Array3f dense = bc.phi0, band = bc.phi0;
  LevelSetWorkspace wd, wb;
  PdeReinitOptions ro;
  ro.bandCells = 6;
  PdeReinitOptions rb = ro;
  rb.narrowBand = true;
  int steps = 0;
  for (int f = 0; f < 2; ++f) {  // 2 x 0.2 s: about 4 cells of motion at the fastest point
    steps += advectLevelSet(g, bc.u, bc.v, bc.w, 0.2, dense, wd, 0.5);
    advectLevelSetBand(g, bc.u, bc.v, bc.w, 0.2, band, wb, 6.0, 0.5);
    reinitializePde(g, dense, wd, ro);
    reinitializePde(g, band, wb, rb);
  }
  double maxDiff = 0, volDense = 0, volBand = 0;
  std::size_t flipped = 0;
  for (std::size_t i = 0; i < dense.size(); ++i) {
    if (std::abs(dense.data[i]) < 2 * g.dx) maxDiff = std::max(maxDiff, double(std::abs(dense.data[i] - band.data[i])));
    volDense += std::clamp(0.5 - dense.data[i] / g.dx, 0.0, 1.0);
    volBand += std::clamp(0.5 - band.data[i] / g.dx, 0.0, 1.0);
    flipped += (dense.data[i] < 0) != (band.data[i] < 0);
    ASSERT_LE(std::abs(band.data[i]), float(6 * g.dx) * (1 + 1e-6f));
  }
  std::printf("[band advection] %d substeps: max |band - dense| within 2 dx of the interface %.2e dx, volume "
              "%.6f vs %.6f cells, %zu cells of other sign\n",
              steps, maxDiff / g.dx, volBand, volDense, flipped);
  EXPECT_LT(maxDiff, 1e-3 * g.dx);
  EXPECT_EQ(flipped, 0u);
  EXPECT_NEAR(volBand, volDense, 1e-4 * volDense);
}

TEST(LevelSetAdvectionBand, NarrowBandReinitAgreesWithDenseInsideTheBand) {
  const BandCase bc;
  const GridShape& g = bc.g;
  Array3f dense, band;
  // A distorted sphere (gradient between 0.7 and 1.3), not clamped: the narrow band must make it a
  // distance as the dense iteration does.
  const Vec3d c(0.45, 0.5, 0.42);
  fill(g, dense, [&](const Vec3d& p) { return ((p - c).norm() - 0.25) * (1 + 0.3 * std::sin(7 * p.x())); });
  band = dense;
  LevelSetWorkspace wd, wb;
  PdeReinitOptions ro;
  ro.bandCells = 6;
  reinitializePde(g, dense, wd, ro);
  ro.narrowBand = true;
  reinitializePde(g, band, wb, ro);
  double maxDiff = 0;
  for (std::size_t i = 0; i < dense.size(); ++i)
    if (std::abs(dense.data[i]) < 3 * g.dx) maxDiff = std::max(maxDiff, double(std::abs(dense.data[i] - band.data[i])));
  std::printf("[band reinit] max |band - dense| within 3 dx: %.2e dx\n", maxDiff / g.dx);
  EXPECT_LT(maxDiff, 1e-3 * g.dx);
  // With a 1-cell margin instead of 3 (the liquid's setting) the band's edge holds +-6 dx sooner; the
  // distances near the interface, which flow outward from it, barely change.
  Array3f bare;
  fill(g, bare, [&](const Vec3d& p) { return ((p - c).norm() - 0.25) * (1 + 0.3 * std::sin(7 * p.x())); });
  LevelSetWorkspace w0;
  ro.bandDilation = 1;
  reinitializePde(g, bare, w0, ro);
  double maxBare = 0;
  for (std::size_t i = 0; i < dense.size(); ++i)
    if (std::abs(dense.data[i]) < 3 * g.dx) maxBare = std::max(maxBare, double(std::abs(dense.data[i] - bare.data[i])));
  std::printf("[band reinit] 1-cell margin: max |band - dense| within 3 dx: %.2e dx\n", maxBare / g.dx);
  EXPECT_LT(maxBare, 2e-3 * g.dx);
}

/// The liquid's reinitialization (systems/liquid.cpp): a 6-cell narrow band, 8 iterations, one cell of
/// dilation; `linear` its linearGhosts.
PdeReinitOptions liquidReinit(bool linear) {
  PdeReinitOptions ro;
  ro.bandCells = 6;
  ro.iterations = 8;
  ro.narrowBand = true;
  ro.bandDilation = 1;
  ro.linearGhosts = linear;
  return ro;
}

// A liquid film two cells thick on the floor (the dam break's film): the walls' zero-gradient stencils
// mirror phi there, which is right for a liquid touching a wall; 100 narrow-band reinitializations leave
// its surface and volume where they were.
TEST(LevelSetPdeReinit, AFilmTwoCellsThickOnTheFloorKeepsItsVolume) {
  GridShape g;
  g.nx = 24; g.ny = 16; g.nz = 8; g.dx = 1.0 / 16;
  for (const double h : {1.3, 2.0, 2.7}) {
    Array3f phi;
    fill(g, phi, [&](const Vec3d& p) { return p.y() - h * g.dx; });
    const double v0 = levelSetVolume(g, phi);
    LevelSetWorkspace ws;
    const PdeReinitOptions ro = liquidReinit(false);
    for (int it = 0; it < 100; ++it) reinitializePde(g, phi, ws, ro);
    double surfaceMove = 0;
    for (int k = 0; k < g.nz; ++k)
      for (int i = 0; i < g.nx; ++i)
        for (int j = 0; j < 4; ++j)
          surfaceMove = std::max(surfaceMove, std::abs(double(phi(i, j, k)) - ((j + 0.5) - h) * g.dx));
    const double dv = levelSetVolume(g, phi) / v0 - 1;
    std::printf("[film reinit] %.1f cells: volume %+.2e, max |phi - distance| in the film's rows %.2e dx\n", h, dv,
                surfaceMove / g.dx);
    EXPECT_LT(std::abs(dv), 1e-5);
    EXPECT_LT(surfaceMove, 1e-3 * g.dx);
  }
}

// A film thinner than half a cell along a wall (the tap's floor): its surface lies between the wall and
// the first cell centres, so no two cells differ in sign. With linearGhosts the continuation beyond the wall
// makes the wall cells interface cells and the sub-cell fix holds them; the zero-gradient extension sees no
// surface and reinitializes the film away (printed). On the floor, on the side wall x = 0 and under the
// ceiling, in the narrow band the liquid uses.
TEST(LevelSetPdeReinit, AFilmThinnerThanHalfACellOnAWallStaysWithLinearGhosts) {
  GridShape g;
  g.nx = 16; g.ny = 20; g.nz = 8; g.dx = 1.0 / 16;
  const double H = g.ny * g.dx;
  for (int wall = 0; wall < 3; ++wall)
    for (const double t : {0.1, 0.25, 0.4}) {
      auto film = [&](const Vec3d& p) {
        return wall == 0 ? p.y() - t * g.dx : wall == 1 ? p.x() - t * g.dx : (H - p.y()) - t * g.dx;
      };
      double kept[2] = {0, 0};
      for (const bool linear : {false, true}) {
        Array3f phi;
        fill(g, phi, film);
        const double v0 = cellFractionVolume(g, phi, Array3u8{}, 0);
        LevelSetWorkspace ws;
        const PdeReinitOptions ro = liquidReinit(linear);
        for (int it = 0; it < 20; ++it) reinitializePde(g, phi, ws, ro);
        kept[linear] = cellFractionVolume(g, phi, Array3u8{}, 0) / v0;
        if (linear) {
          double worst = 0;  // the film's own cells and the distances above them
          for (int k = 0; k < g.nz; ++k)
            for (int j = 0; j < g.ny; ++j)
              for (int i = 0; i < g.nx; ++i) {
                const double d = film(g.cellCenter(i, j, k));
                if (d < 4 * g.dx) worst = std::max(worst, std::abs(double(phi(i, j, k)) - d));
              }
          EXPECT_LT(worst, 1e-4 * g.dx) << "wall " << wall << ", t " << t;
        }
      }
      std::printf("[thin film reinit] wall %d, %.2f dx thick: volume kept %.4f zero-gradient, %.6f linear\n", wall, t,
                  kept[0], kept[1]);
      EXPECT_NEAR(kept[1], 1.0, 1e-4);
      EXPECT_LT(kept[0], 0.5);  // what the zero-gradient extension does to it
    }
}

// A film thinner than half a cell whose row above is not one cell farther from its surface, through one
// reinitialization. Under a nearer row (phi_1 - phi_0 = 0.6 dx: that row measures another surface, a film's
// edge or a jet) the floor's cells keep their value and their liquid fraction 1/2 - phi/dx; the
// continuation's distance h phi_0 / |phi_1 - phi_0| would have thinned each film by that ratio (0.3 cells
// to 0.17). Stretched along the wall's normal (phi = 1.3 (y - t), as an advection leaves a thinning film)
// they take the continuation's distance, which puts the surface back at t; keeping the value would read the
// film as 0.5 - 1.3 (0.5 - t) cells thick (0.24 for t = 0.3, 0.37 for 0.4).
TEST(LevelSetPdeReinit, AWallFilmKeepsItsSurfaceWhateverTheRowAbove) {
  GridShape g;
  g.nx = 12; g.ny = 12; g.nz = 4; g.dx = 1.0 / 12;
  const PdeReinitOptions ro = liquidReinit(true);
  // Thinner films under a row 0.6 dx farther are not seen as films at all (the continuation's zero lies
  // beyond the wall unless phi_1 - phi_0 > 2 phi_0): 0.25 cells and up.
  for (const double t : {0.25, 0.3, 0.4}) {  // film thickness, cells
    for (const bool stretched : {false, true}) {
      Array3f phi;
      fill(g, phi, [&](const Vec3d& p) {
        const double y = p.y() / g.dx;
        if (stretched) return 1.3 * (y - t) * g.dx;
        return (y < 1 ? 0.5 - t : 0.5 - t + 0.6 + (y - 1.5)) * g.dx;
      });
      LevelSetWorkspace ws;
      reinitializePde(g, phi, ws, ro);
      double floor = 0;
      for (int k = 0; k < g.nz; ++k)
        for (int i = 0; i < g.nx; ++i) floor += std::clamp(0.5 - double(phi(i, 0, k)) / g.dx, 0.0, 1.0);
      floor /= g.nx * g.nz;
      std::printf("[wall film] %.2f cells thick, row above %s: floor fraction %.5f\n", t,
                  stretched ? "stretched (slope 1.3)" : "0.6 dx farther", floor);
      // Stretched, the wall cells relax toward the continuation's distance over the liquid's 8 pseudo-time
      // steps, which take them 93% of the way.
      EXPECT_NEAR(floor, t, stretched ? 0.01 : 1e-5) << (stretched ? "stretched" : "nearer row above");
    }
  }
}

// The continuation changes nothing where the surface is away from the walls: a sphere in the middle and one
// touching the floor at a right angle (a column standing on it) reinitialize alike either way, and no liquid
// appears in a wall cell the surface does not reach (phi0 > dx / 2); a film on half the floor does not creep
// over the other half.
TEST(LevelSetPdeReinit, LinearGhostsLeaveSurfacesAwayFromOrAcrossWallsAlone) {
  GridShape g;
  g.nx = g.ny = g.nz = 24; g.dx = 1.0 / 24;
  const Vec3d c(0.5, 0.5, 0.5);
  for (const int shape : {0, 1}) {
    auto f = [&](const Vec3d& p) {
      if (shape == 0) return 1.3 * ((p - c).norm() - 0.25);  // not a distance: the reinitialization has work
      return 1.3 * (std::hypot(p.x() - 0.5, p.z() - 0.5) - 0.2);  // a cylinder standing on the floor
    };
    Array3f a, b;
    fill(g, a, f);
    fill(g, b, f);
    LevelSetWorkspace wa, wb;
    PdeReinitOptions ro;
    ro.bandCells = 6;
    reinitializePde(g, a, wa, ro);
    ro.linearGhosts = true;
    reinitializePde(g, b, wb, ro);
    double diffNearSurface = 0, dryWallLiquid = 0;
    for (int k = 0; k < g.nz; ++k)
      for (int j = 0; j < g.ny; ++j)
        for (int i = 0; i < g.nx; ++i) {
          if (std::abs(a(i, j, k)) < 2 * g.dx) diffNearSurface = std::max(diffNearSurface, double(std::abs(a(i, j, k) - b(i, j, k))));
          const bool wallCell = i == 0 || j == 0 || k == 0 || i == g.nx - 1 || j == g.ny - 1 || k == g.nz - 1;
          if (wallCell && f(g.cellCenter(i, j, k)) > 0.5 * g.dx) dryWallLiquid += std::clamp(0.5 - b(i, j, k) / g.dx, 0.0, 1.0);
        }
    std::printf("[linear ghosts] shape %d: max |difference| within 2 dx of the surface %.2e dx, liquid on dry wall cells %.2e cells\n",
                shape, diffNearSurface / g.dx, dryWallLiquid);
    EXPECT_LT(diffNearSurface, 1e-3 * g.dx);
    EXPECT_EQ(dryWallLiquid, 0.0);
  }
  // A film 0.3 dx thick on the floor's left half, the right half dry: 100 narrow-band reinitializations
  // leave the dry half dry (no creep along the wall) and the film where it was.
  Array3f phi;
  auto film = [&](const Vec3d& p) {
    const double t = 0.3 * g.dx, edge = 0.5;
    return p.x() < edge ? p.y() - t : std::hypot(p.x() - edge, std::max(0.0, p.y() - t));
  };
  fill(g, phi, film);
  LevelSetWorkspace ws;
  const PdeReinitOptions ro = liquidReinit(true);
  const double before = cellFractionVolume(g, phi, Array3u8{}, 0) / (g.dx * g.dx * g.dx);
  double after = 0, dryAfter = 0;
  for (int it = 0; it < 100; ++it) reinitializePde(g, phi, ws, ro);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double f = std::clamp(0.5 - phi(i, j, k) / g.dx, 0.0, 1.0);
        after += f;
        if (g.cellCenter(i, j, k).x() > 0.5 + g.dx) dryAfter += f;
      }
  std::printf("[linear ghosts] half-floor film: %.3f -> %.3f cells of liquid, %.2e on the dry half\n", before, after, dryAfter);
  EXPECT_NEAR(after / before, 1.0, 1e-4);
  EXPECT_EQ(dryAfter, 0.0);
}

TEST(LevelSetAdvectionBand, BitIdenticalAtOneAndTwoThreads) {
  const BandCase bc;
  auto run = [&](int threads) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
    Array3f phi = bc.phi0;
    LevelSetWorkspace ws;
    PdeReinitOptions ro;
    ro.bandCells = 6;
    ro.narrowBand = true;
    advectLevelSetBand(bc.g, bc.u, bc.v, bc.w, 0.1, phi, ws, 6.0);
    reinitializePde(bc.g, phi, ws, ro);
    return phi;
  };
  const Array3f a = run(1), b = run(2);
  EXPECT_EQ(a.data, b.data);
}

// Found by the ASan+UBSan pass (scripts/sanitize.sh asan-full): a still flow made the chunk length
// int(floor(1 / 1e-12)), a float-to-int conversion out of range (undefined behaviour, reported for every
// still liquid: Liquid.StillPoolStaysStill and eight more). A still or slow flow is now one chunk, and
// leaves the interface where it is.
TEST(LevelSetAdvectionBand, AStillOrSlowFlowLeavesTheInterfaceInPlace) {
  const BandCase bc;
  for (const double speed : {0.0, 1e-9}) {
    Array3f u, v, w, phi = bc.phi0;
    fillMac(bc.g, u, v, w, [&](const Vec3d&) { return Vec3d(speed, 0, 0); });
    LevelSetWorkspace ws;
    EXPECT_GE(advectLevelSetBand(bc.g, u, v, w, 0.1, phi, ws, 6.0), 1);
    double maxMove = 0;
    for (std::size_t i = 0; i < phi.size(); ++i)
      if (std::abs(bc.phi0.data[i]) < 4 * bc.g.dx) maxMove = std::max(maxMove, double(std::abs(phi.data[i] - bc.phi0.data[i])));
    // It moves by speed * dt = 1e-10 m at most (0 when still), far below a float's resolution of phi here.
    EXPECT_LE(maxMove, 1e-7) << "speed " << speed;
  }
}

// The open sides of a liquid (PhysBAM's BOUNDARY_PHI_WATER): a vertical sheet of liquid three cells thick
// that spans the whole height of a domain whose top is open, in air falling at 1 m/s. Air comes in at the
// top, so the sheet's top falls with the flow, as the top of the same sheet ending inside the domain does. With the top's zero-gradient extension alone the
// sheet stays whole, as ball_pool.json's thread of liquid did: a y-invariant sheet that the inflow rebuilds
// as fast as it falls. Flow leaving through the top, flow slower than the tolerance, and a wall top keep
// the extension (the sheet stays whole).
TEST(LevelSetAdvectionBand, AirFlowsInThroughAnOpenSideAndLiquidDoesNot) {
  GridShape g;
  g.nx = 16; g.ny = 32; g.nz = 4;
  g.dx = 1.0 / 32;
  const auto sheet = [&](double topY) {
    Array3f phi;
    phi.resize(g.nx, g.ny, g.nz);
    for (int k = 0; k < g.nz; ++k)
      for (int j = 0; j < g.ny; ++j)
        for (int i = 0; i < g.nx; ++i) {
          const Vec3d c = g.cellCenter(i, j, k);
          phi(i, j, k) = float(std::max(std::abs(c.x() - 0.25) - 1.5 * g.dx, c.y() - topY));
        }
    return phi;
  };
  // The height of the sheet in its middle column: where phi crosses zero above its highest liquid cell.
  const auto top = [&](const Array3f& phi) {
    int j = -1;
    for (int jj = 0; jj < g.ny; ++jj)
      if (phi(8, jj, 1) < 0) j = jj;
    if (j == g.ny - 1) return 1.0;
    const double a = phi(8, j, 1), b = phi(8, j + 1, 1);
    return (j + 0.5 + a / (a - b)) * g.dx;
  };
  const auto run = [&](const Array3f& phi0, double speed, BoundaryKind topSide, bool withInflow, int steps = 10) {
    Array3f u, v, w, phi = phi0;
    fillMac(g, u, v, w, [&](const Vec3d&) { return Vec3d(0, speed, 0); });
    OpenSideInflow inflow;
    inflow.boundary.fill(BoundaryKind::Wall);
    inflow.boundary[3] = topSide;  // y+
    inflow.tolerance = 9.81 / 24;
    LevelSetWorkspace ws;
    PdeReinitOptions ro;  // as the liquid does after each advection
    ro.bandCells = 4;
    ro.narrowBand = true;
    for (int s = 0; s < steps; ++s) {
      advectLevelSetBand(g, u, v, w, 0.025, phi, ws, 4.0, 0.5, withInflow ? &inflow : nullptr);
      reinitializePde(g, phi, ws, ro);
    }
    return top(phi);
  };
  const Array3f whole = sheet(2.0), inside = sheet(0.875);
  const double insideFall = 0.875 - run(inside, -1.0, BoundaryKind::Wall, true);
  const double openFall = 1.0 - run(whole, -1.0, BoundaryKind::Open, true);
  // The speed once the new top has formed, from 0.15 s to 0.4 s.
  const double speed = (run(whole, -1.0, BoundaryKind::Open, true, 6) - run(whole, -1.0, BoundaryKind::Open, true, 16)) / 0.25;
  const double extended = run(whole, -1.0, BoundaryKind::Open, false), leaving = run(whole, 1.0, BoundaryKind::Open, true);
  const double slow = run(whole, -0.2, BoundaryKind::Open, true), walled = run(whole, -1.0, BoundaryKind::Wall, true);
  std::printf("[open top] in 0.25 s at 1 m/s down the sheet's top falls %.3f m from the open top, %.3f m from inside the "
              "domain (the flow: 0.25), then at %.3f m/s; it stays at %.3f with a zero-gradient top, %.3f with the flow "
              "leaving, %.3f below the tolerance, %.3f under a wall\n",
              openFall, insideFall, speed, extended, leaving, slow, walled);
  // The new top forms a cell or two late (measured 2.0 cells: the first substeps' tip at the boundary,
  // where the reinitialization sees a zero-gradient side), then falls with the flow.
  EXPECT_NEAR(insideFall, 0.25, 0.1 * g.dx);
  EXPECT_NEAR(openFall, insideFall, 2.5 * g.dx);
  EXPECT_NEAR(speed, 1.0, 0.05);
  EXPECT_DOUBLE_EQ(extended, 1.0);
  EXPECT_DOUBLE_EQ(leaving, 1.0);
  EXPECT_DOUBLE_EQ(slow, 1.0);
  EXPECT_DOUBLE_EQ(walled, 1.0);
}

}  // namespace
}  // namespace mb
