// Checks of level-set normals and curvature: kappa = 2/R on a sphere of radius 10 dx (and 1/R on a
// cylinder) within a few percent, zero on planes up to the domain boundary, unit normals along the radius;
// the sub-cell crossing volume exact for a film on a wall.
#include "engine/levelset/geometry.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

namespace mb {
namespace {

template <class F>
void fill(const GridShape& g, Array3f& a, F f) {
  a.resize(g.nx, g.ny, g.nz);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) a(i, j, k) = float(f(g.cellCenter(i, j, k)));
}

TEST(LevelSetGeometry, SphereCurvatureIsTwoOverR) {
  GridShape g;
  g.nx = g.ny = g.nz = 32;
  g.dx = 0.1;
  const Vec3d c = g.origin + Vec3d(1.63, 1.58, 1.61);
  const double R = 10 * g.dx;
  Array3f phi, kappa;
  fill(g, phi, [&](const Vec3d& p) { return (p - c).norm() - R; });
  computeCurvature(phi, g.dx, kappa);
  // At the cells within one cell of the sphere: kappa(cell) against the exact 2/r of the cell's own level
  // set, and the interface value 2/R estimated by kappa / (1 - phi kappa / 2) (kappa(r) = 2/r, r = R + phi).
  double worstCell = 0, meanIface = 0;
  int n = 0;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double d = phi(i, j, k);
        if (std::abs(d) > g.dx) continue;
        const double r = (g.cellCenter(i, j, k) - c).norm();
        const double kc = kappa(i, j, k);
        worstCell = std::max(worstCell, std::abs(kc * r / 2 - 1));
        meanIface += kc / (1 - d * kc / 2);
        ++n;
      }
  meanIface /= n;
  std::printf("[curvature] sphere R = 10 dx: %d cells, worst relative error vs 2/r %.4f, interface mean %.5f "
              "(2/R = %.5f)\n", n, worstCell, meanIface, 2 / R);
  EXPECT_LT(worstCell, 0.02);
  EXPECT_NEAR(meanIface, 2 / R, 0.01 * 2 / R);

  Array3f nx, ny, nz;
  computeNormals(phi, g.dx, nx, ny, nz);
  double worstDot = 1;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        if (std::abs(phi(i, j, k)) > 3 * g.dx) continue;
        const Vec3d radial = (g.cellCenter(i, j, k) - c).normalized();
        const Vec3d nn(nx(i, j, k), ny(i, j, k), nz(i, j, k));
        EXPECT_NEAR(nn.norm(), 1.0, 1e-5);
        worstDot = std::min(worstDot, nn.dot(radial));
      }
  EXPECT_GT(worstDot, 0.999);
}

TEST(LevelSetGeometry, CylinderCurvatureIsOneOverR) {
  GridShape g;
  g.nx = 30; g.ny = 30; g.nz = 5;  // a thin slab along the cylinder axis (z), boundary stencils included
  g.dx = 1.0;
  const Vec3d c(15.2, 14.9, 0);
  const double R = 10;
  Array3f phi, kappa;
  fill(g, phi, [&](const Vec3d& p) { return std::hypot(p.x() - c.x(), p.y() - c.y()) - R; });
  computeCurvature(phi, g.dx, kappa);
  double worst = 0;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        if (std::abs(phi(i, j, k)) > g.dx) continue;
        const double r = R + phi(i, j, k);
        worst = std::max(worst, std::abs(kappa(i, j, k) * r - 1));
      }
  std::printf("[curvature] cylinder R = 10 dx: worst relative error vs 1/r %.4f\n", worst);
  EXPECT_LT(worst, 0.02);
}

TEST(LevelSetGeometry, PlaneHasZeroCurvatureUpToTheBoundary) {
  GridShape g;
  g.nx = 9; g.ny = 7; g.nz = 8;
  g.dx = 0.5;
  const Vec3d n = Vec3d(0.3, -0.5, 0.8).normalized();
  Array3f phi, kappa, nx, ny, nz;
  fill(g, phi, [&](const Vec3d& p) { return n.dot(p) - 1.1; });
  computeCurvature(phi, g.dx, kappa);
  computeNormals(phi, g.dx, nx, ny, nz);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        EXPECT_NEAR(kappa(i, j, k), 0.0, 1e-4);  // float phi, second differences / dx^2
        EXPECT_NEAR(nx(i, j, k), n.x(), 1e-5);
        EXPECT_NEAR(ny(i, j, k), n.y(), 1e-5);
        EXPECT_NEAR(nz(i, j, k), n.z(), 1e-5);
      }
  // The clamp: a kink sharper than one cell is limited to 1/dx.
  Array3f vee;
  fill(g, vee, [&](const Vec3d& p) { return std::abs(p.x() - 2.25) - 0.1; });
  computeCurvature(vee, g.dx, kappa);
  for (float kv : kappa.data) EXPECT_LE(std::abs(kv), 1.0 / g.dx + 1e-6);
}

// The two volume measures: the smeared Heaviside (levelSetVolume) and the sub-cell crossing
// (cellFractionVolume, the liquid's). A film on the floor, from a twentieth of a cell to two cells: the
// crossing is exact, the Heaviside counts the half of its width that lies beyond the wall (printed). A
// sphere of 8 cells' radius in the middle, at 7 sub-cell offsets: the crossing within 0.5% of 4/3 pi R^3
// (the smeared Heaviside, printed, overcounts it by 1.4%: its width over the curved surface).
TEST(LevelSetGeometry, CellFractionVolumeIsExactForAFilmOnAWall) {
  GridShape g;
  g.nx = 12; g.ny = 12; g.nz = 12; g.dx = 1.0 / 12;
  const double floorArea = g.nx * g.nz * g.dx * g.dx;
  for (const double t : {0.05, 0.3, 0.5, 0.8, 2.0}) {
    Array3f phi;
    fill(g, phi, [&](const Vec3d& p) { return p.y() - t * g.dx; });
    const double exact = floorArea * t * g.dx;
    const double crossing = cellFractionVolume(g, phi, Array3u8{}, 0), smeared = levelSetVolume(g, phi);
    std::printf("[volume measures] film %.2f dx: crossing %+.2e, smeared Heaviside %+.3f of the film\n", t,
                crossing / exact - 1, smeared / exact - 1);
    EXPECT_NEAR(crossing / exact, 1.0, 1e-5);
  }
  GridShape s;
  s.nx = s.ny = s.nz = 24; s.dx = 1.0 / 24;
  const double R = 8 * s.dx, V = 4.0 / 3.0 * 3.14159265358979 * R * R * R;
  for (int o = 0; o < 7; ++o) {
    const Vec3d c = Vec3d(0.5, 0.5, 0.5) + Vec3d(0.13, 0.29, 0.41) * (o * s.dx / 7);
    Array3f phi;
    fill(s, phi, [&](const Vec3d& p) { return (p - c).norm() - R; });
    const double crossing = cellFractionVolume(s, phi, Array3u8{}, 0) / V - 1, smeared = levelSetVolume(s, phi) / V - 1;
    if (o == 0 || o == 6) std::printf("[volume measures] sphere of 8 cells, offset %d/7: crossing %+.4f, smeared %+.4f\n", o, crossing, smeared);
    EXPECT_NEAR(crossing, 0.0, 5e-3) << o;
  }
}

}  // namespace
}  // namespace mb
