// Checks of level-set reinitialization: the zero isocontour stays put (sub-cell), the result is a
// distance (|grad phi| = 1) in the band, planes are reproduced exactly, and the band is clamped.
#include "tests/support/grid_fill.h"
#include "engine/levelset/reinit.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>

namespace mb {
namespace {

using test::fill;
using test::fillMac;

GridShape cube(int n, double dx) {
  GridShape g;
  g.nx = g.ny = g.nz = n;
  g.dx = dx;
  g.origin = Vec3d(-1.0, 0.5, 2.0);
  return g;
}

// phi = (r - R)(1 + 0.5 x'), x' in [-1, 1]: the zero set is the sphere, |grad phi| ranges over [0.5, 1.5].
TEST(Reinit, DistortedSphereKeepsItsInterfaceAndBecomesADistance) {
  const GridShape g = cube(40, 0.05);
  const Vec3d c = g.origin + Vec3d(1.0, 1.02, 0.98);
  const double R = 0.55, L = 1.0;
  auto sd = [&](const Vec3d& p) { return (p - c).norm() - R; };
  Array3f phi;
  fill(g, phi, [&](const Vec3d& p) { return sd(p) * (1 + 0.5 * (p.x() - c.x()) / L); });
  ReinitWorkspace ws;
  const int band = 6;
  const int rounds = reinitialize(g, phi, band, ws);
  double ifaceErr = 0, bandErr = 0, gradDev = 0, gradMean = 0;
  int nGrad = 0;
  for (int k = 1; k < g.nz - 1; ++k)
    for (int j = 1; j < g.ny - 1; ++j)
      for (int i = 1; i < g.nx - 1; ++i) {
        const double exact = sd(g.cellCenter(i, j, k));
        const double e = std::abs(phi(i, j, k) - exact);
        if (std::abs(exact) < g.dx) ifaceErr = std::max(ifaceErr, e);
        if (std::abs(exact) < (band - 1) * g.dx) bandErr = std::max(bandErr, e);
        const bool inBand = std::abs(exact) > 1.5 * g.dx && std::abs(exact) < (band - 2) * g.dx;
        if (inBand && (g.cellCenter(i, j, k) - c).norm() > 4 * g.dx) {  // away from the kink at the centre
          const double gn = levelSetGradient(phi, g.dx, i, j, k).norm();
          gradDev = std::max(gradDev, std::abs(gn - 1));
          gradMean += gn;
          ++nGrad;
        }
        if (std::abs(exact) > (band + 1) * g.dx) { ASSERT_EQ(std::abs(phi(i, j, k)), float(band * g.dx)); }
        if (std::abs(exact) > 0.5 * g.dx) { ASSERT_EQ(phi(i, j, k) > 0, exact > 0); }
      }
  gradMean /= nGrad;
  std::printf("rounds %d, interface err %.3f dx, band err %.3f dx, |grad| mean %.4f max dev %.3f\n", rounds,
              ifaceErr / g.dx, bandErr / g.dx, gradMean, gradDev);
  EXPECT_LT(ifaceErr, 0.1 * g.dx);   // the zero isocontour (and the distances next to it) moved < 0.1 dx
  EXPECT_LT(bandErr, 0.5 * g.dx);    // first-order sweeping error in the band
  EXPECT_NEAR(gradMean, 1.0, 0.02);
  EXPECT_LT(gradDev, 0.15);
}

TEST(Reinit, ScaledPlaneBecomesExactDistance) {
  const GridShape g = cube(24, 0.1);
  const Vec3d n = Vec3d(0.3, 0.8, -0.5).normalized();
  const Vec3d p0 = g.origin + Vec3d(1.13, 1.21, 1.17);
  auto sd = [&](const Vec3d& p) { return n.dot(p - p0); };
  Array3f phi;
  fill(g, phi, [&](const Vec3d& p) { return 3.7 * sd(p); });
  ReinitWorkspace ws;
  reinitialize(g, phi, 4, ws);
  double err = 0;
  // Away from the domain boundary: there an upwind neighbour is missing, the one-sided update
  // overestimates the distance, and that error travels along the characteristics (normal to the plane)
  // at most a couple of cells into this 2 dx band.
  for (int k = 3; k < g.nz - 3; ++k)
    for (int j = 3; j < g.ny - 3; ++j)
      for (int i = 3; i < g.nx - 3; ++i) {
        const double e = sd(g.cellCenter(i, j, k));
        if (std::abs(e) < 2 * g.dx) err = std::max(err, std::abs(phi(i, j, k) - e));
      }
  EXPECT_LT(err, 1e-3 * g.dx);  // float rounding of phi and its differences
}

TEST(Reinit, BitIdenticalAtOneAndTwoThreads) {
  const GridShape g = cube(30, 0.05);
  Array3f phi0;
  fill(g, phi0, [&](const Vec3d& p) {
    const Vec3d q = p - g.origin;
    return (std::sin(5 * q.x()) * std::cos(4 * q.y()) + 0.3 * q.z() - 0.2) * (1.2 + std::sin(3 * q.z()));
  });
  Array3f out[2] = {phi0, phi0};
  for (int t = 0; t < 2; ++t) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(t + 1));
    ReinitWorkspace ws;
    reinitialize(g, out[t], 5, ws);
  }
  EXPECT_EQ(0, std::memcmp(out[0].ptr(), out[1].ptr(), out[0].size() * sizeof(float)));
}

// The sweeps run in the box around the interface cells grown by ceil(sqrt(3) band) + 1 cells only. A small
// distorted sphere near one corner of a 96^3 grid: every cell within the band of the sphere must come
// under the cap with its distance (a box too tight leaves the cap beyond the interface cells' box), and
// every cell beyond it is the cap exactly.
TEST(Reinit, TheBandReachesItsWidthAroundASmallInterfaceInALargeGrid) {
  const int band = 5, n = 96;
  const double dx = 0.05, R = 0.4;
  const GridShape g = cube(n, dx);
  const Vec3d c = g.origin + Vec3d(22.0, 21.6, 22.3) * dx;
  auto sd = [&](const Vec3d& p) { return (p - c).norm() - R; };
  Array3f phi;
  fill(g, phi, [&](const Vec3d& p) { return sd(p) * (1 + 0.5 * std::tanh((p.x() - c.x()) / (R + band * dx))); });
  ReinitWorkspace ws;
  reinitialize(g, phi, band, ws);
  double bandErr = 0;
  int inBand = 0;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const double exact = sd(g.cellCenter(i, j, k));
        if (std::abs(exact) < (band - 1) * dx) {
          bandErr = std::max(bandErr, std::abs(phi(i, j, k) - exact));
          ++inBand;
        }
        if (std::abs(exact) > (band + 1) * dx) { ASSERT_EQ(std::abs(phi(i, j, k)), float(band * dx)); }
      }
  std::printf("%d cells within band - 1 of the sphere, max error %.3f dx\n", inBand, bandErr / dx);
  EXPECT_GT(inBand, 2000);
  EXPECT_LT(bandErr, 0.5 * dx);
}

}  // namespace
}  // namespace mb
