// Checks of constant extension along the normal: a field constant along the normals of a sphere is
// reproduced, a linear field extended from a planar interface equals its value at the closest point
// (exactly, up to float rounding), both sides work, the band is respected, and the result does not depend
// on the thread count. The MAC face version (extrapolateMacVelocity): linear velocities tangent to a tilted
// surface are extended exactly, an axis-normal surface gives the closest-point value, the band is respected.
// The extension into a region of cells (extendIntoCells, the liquid inside solids): a plane continues
// straight through a pillar, a submerged block holds liquid and a dry one air, the rest is untouched, and
// in a moving block's cells the constant extension keeps the liquid pushed away from it liquid.
#include "engine/levelset/extrapolate.h"
#include "engine/levelset/evolve.h"
#include "tests/support/grid_fill.h"

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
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

GridShape cube(int n, double dx) {
  GridShape g;
  g.nx = g.ny = g.nz = n;
  g.dx = dx;
  g.origin = Vec3d(0.3, -0.2, 0.1);
  return g;
}

TEST(Extrapolate, FieldConstantAlongSphereNormalsIsReproduced) {
  const GridShape g = cube(48, 1.0 / 48);
  const Vec3d c = g.origin + Vec3d(0.49, 0.51, 0.5);
  const double R = 0.25;  // 12 cells
  // q depends on the direction from the centre only: constant along every normal of the sphere.
  auto qExact = [&](const Vec3d& p) {
    const Vec3d n = (p - c).normalized();
    return 1.0 + n.x() + 0.5 * n.y() * n.z();
  };
  for (KnownSide side : {KnownSide::Inside, KnownSide::Outside}) {
    Array3f phi, q;
    fill(g, phi, [&](const Vec3d& p) { return (p - c).norm() - R; });
    const bool inside = side == KnownSide::Inside;
    // Garbage where the field is unknown, so every unknown cell in the band must be written.
    fill(g, q, [&](const Vec3d& p) {
      const double d = (p - c).norm() - R;
      return (inside ? d <= 0 : d > 0) ? qExact(p) : 1e6;
    });
    ExtrapolationWorkspace ws;
    const int band = 5;
    const std::size_t written = extrapolateField(g, phi, side, band, q, ws);
    double worst = 0, mean = 0;
    std::size_t n = 0;
    for (int k = 0; k < g.nz; ++k)
      for (int j = 0; j < g.ny; ++j)
        for (int i = 0; i < g.nx; ++i) {
          const Vec3d p = g.cellCenter(i, j, k);
          const double d = phi(i, j, k);
          const bool unknown = inside ? d > 0 : d <= 0;
          if (!unknown) continue;
          if (std::abs(d) > band * g.dx) continue;
          if ((p - c).norm() < 2 * g.dx) continue;  // directions are ill-defined at the centre
          const double e = std::abs(q(i, j, k) - qExact(p));
          worst = std::max(worst, e);
          mean += e;
          ++n;
        }
    mean /= double(n);
    std::printf("[extrapolate] sphere, known %s: %zu cells written, error mean %.4f max %.4f\n",
                inside ? "inside" : "outside", written, mean, worst);
    // q varies by O(1) over the sphere; the first-order extension error grows like dx |phi| / r, largest
    // deep inside (r = 7 dx at the band's inner edge). Measured: mean 0.005 / 0.007, max 0.020 / 0.046.
    EXPECT_LT(mean, 0.01);
    EXPECT_LT(worst, 0.1);
    // Cells beyond the band keep their old values.
    std::size_t beyond = 0, beyondKept = 0;
    for (std::size_t i = 0; i < phi.size(); ++i) {
      const double d = phi.data[i];
      if ((inside ? d > 0 : d <= 0) && std::abs(d) > band * g.dx) {
        ++beyond;
        beyondKept += q.data[i] == 1e6f;
      }
    }
    EXPECT_EQ(beyond, beyondKept);
  }
}

TEST(Extrapolate, LinearFieldFromPlanarInterfaceTakesItsClosestPointValue) {
  const GridShape g = cube(32, 0.05);
  const Vec3d n = Vec3d(0.4, -0.7, 0.55).normalized();
  const Vec3d p0 = g.origin + Vec3d(0.81, 0.77, 0.83);
  const Vec3d a(0.7, 1.3, -0.9);  // the linear field's gradient, oblique to n
  auto lin = [&](const Vec3d& p) { return 2.0 + a.dot(p - g.origin); };
  auto dist = [&](const Vec3d& p) { return n.dot(p - p0); };
  for (KnownSide side : {KnownSide::Inside, KnownSide::Outside}) {
    const bool inside = side == KnownSide::Inside;
    Array3f phi, q;
    fill(g, phi, dist);
    fill(g, q, [&](const Vec3d& p) { return (inside ? dist(p) <= 0 : dist(p) > 0) ? lin(p) : -7.0; });
    ExtrapolationWorkspace ws;
    extrapolateField(g, phi, side, 6, q, ws);
    double worst = 0;
    int checked = 0;
    for (int k = 0; k < g.nz; ++k)
      for (int j = 0; j < g.ny; ++j)
        for (int i = 0; i < g.nx; ++i) {
          const Vec3d p = g.cellCenter(i, j, k);
          const double d = phi(i, j, k);
          if ((inside ? d <= 0 : d > 0) || std::abs(d) > 6 * g.dx) continue;
          // The upwind scheme's domain of dependence reaches back along each axis a until |phi| drops to 0,
          // i.e. |phi| / |n_a| from the cell; where it meets the domain boundary an axis is missing from the
          // stencil, so only cells whose dependence box stays two cells inside are exact.
          const Vec3d ci = (p - g.origin) / g.dx;
          bool inner = true;
          for (int a = 0; a < 3; ++a) {
            const double reach = std::abs(d) / std::abs(n[a]) / g.dx;
            const int na = a == 0 ? g.nx : (a == 1 ? g.ny : g.nz);
            inner &= ci[a] - reach > 2 && ci[a] + reach < na - 2;
          }
          if (!inner) continue;
          ++checked;
          const Vec3d cp = p - dist(p) * n;
          worst = std::max(worst, std::abs(q(i, j, k) - lin(cp)));
        }
    std::printf("[extrapolate] plane, linear field, known %s: max error %.2e over %d cells\n",
                inside ? "inside" : "outside", worst, checked);
    EXPECT_GT(checked, 300);
    EXPECT_LT(worst, 2e-5);  // exact up to float rounding (q ~ 3)
  }
}

TEST(Extrapolate, NormalGradientIsRemoved) {
  // q = 1 + 5 phi inside a sphere (gradient along the normal): the extension is q on the interface, 1.
  const GridShape g = cube(40, 0.025);
  const Vec3d c = g.origin + Vec3d(0.5, 0.5, 0.5);
  Array3f phi, q;
  fill(g, phi, [&](const Vec3d& p) { return (p - c).norm() - 0.3; });
  fill(g, q, [&](const Vec3d& p) {
    const double d = (p - c).norm() - 0.3;
    return d <= 0 ? 1.0 + 5.0 * d : 0.0;
  });
  ExtrapolationWorkspace ws;
  extrapolateField(g, phi, KnownSide::Inside, 4, q, ws);
  double worst = 0;
  for (std::size_t i = 0; i < phi.size(); ++i)
    if (phi.data[i] > 0 && phi.data[i] <= 4 * g.dx) worst = std::max(worst, std::abs(q.data[i] - 1.0));
  std::printf("[extrapolate] sphere, q = 1 + 5 phi: max error %.2e (the field drops by %.3f per cell)\n", worst,
              5 * g.dx);
  // The crossing value comes from linear extrapolation along an axis, whose error on a curved interface is
  // O(dx^2 / R) (measured 0.007 = 6% of one cell's change here); constant extension from the nearest known
  // cell would be off by up to a whole cell's change, 0.125.
  EXPECT_LT(worst, 0.1 * 5 * g.dx);
}

TEST(Extrapolate, BitIdenticalAtOneAndTwoThreads) {
  const GridShape g = cube(30, 0.04);
  const Vec3d c = g.origin + Vec3d(0.6, 0.55, 0.6);
  Array3f phi, q0;
  fill(g, phi, [&](const Vec3d& p) { return (p - c).norm() - 0.35; });
  fill(g, q0, [&](const Vec3d& p) { return std::sin(7 * p.x()) + p.y() * p.z(); });
  auto run = [&](int threads) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
    Array3f q = q0;
    ExtrapolationWorkspace ws;
    extrapolateField(g, phi, KnownSide::Inside, 5, q, ws);
    return q;
  };
  EXPECT_EQ(run(1).data, run(2).data);
}

// ---- MAC face velocities ----

/// Face-centre positions of the three axes, for checks.
Vec3d facePos(const GridShape& g, int axis, int i, int j, int k) {
  Vec3d p = g.origin + g.dx * Vec3d(i + 0.5, j + 0.5, k + 0.5);
  p[axis] -= 0.5 * g.dx;
  return p;
}

/// A face touches a liquid cell (phi < 0): the known faces of extrapolateMacVelocity.
bool faceKnown(const Array3f& phi, int axis, int i, int j, int k) {
  int lo[3] = {i, j, k};
  lo[axis] -= 1;
  const int n[3] = {phi.nx, phi.ny, phi.nz};
  const bool hasLo = lo[axis] >= 0, hasHi = (axis == 0 ? i : axis == 1 ? j : k) < n[axis];
  return (hasLo && phi(lo[0], lo[1], lo[2]) < 0) || (hasHi && phi(i, j, k) < 0);
}

/// Runs over every face of every axis: f(axis, i, j, k, value&).
template <class F>
void forFaces(Array3f* vel[3], F f) {
  for (int a = 0; a < 3; ++a)
    for (int k = 0; k < vel[a]->nz; ++k)
      for (int j = 0; j < vel[a]->ny; ++j)
        for (int i = 0; i < vel[a]->nx; ++i) f(a, i, j, k, (*vel[a])(i, j, k));
}

TEST(ExtrapolateMac, LinearVelocityTangentToTiltedSurfaceIsExact) {
  // A tilted planar surface; each velocity component is linear with its gradient in the surface's plane,
  // so it is constant along the normals: the extension must reproduce the linear function itself.
  const GridShape g = cube(32, 1.0 / 32);
  const Vec3d n = Vec3d(0.35, 0.85, 0.25).normalized();
  const Vec3d p0 = g.origin + Vec3d(0.5, 0.47, 0.5);
  const Vec3d t1 = n.cross(Vec3d(1, 0, 0)).normalized(), t2 = n.cross(t1);
  const Vec3d b[3] = {0.8 * t1 + 0.3 * t2, -0.6 * t1 + 1.1 * t2, 0.4 * t1 - 0.9 * t2};
  auto lin = [&](int a, const Vec3d& p) { return (a == 0 ? 1.0 : a == 1 ? -0.5 : 0.3) + b[a].dot(p - g.origin); };
  Array3f phi, u, v, w;
  test::fill(g, phi, [&](const Vec3d& p) { return n.dot(p - p0); });
  test::fillMac(g, u, v, w, [&](const Vec3d& p) { return Vec3d(lin(0, p), lin(1, p), lin(2, p)); });
  Array3f* vel[3] = {&u, &v, &w};
  forFaces(vel, [&](int a, int i, int j, int k, float& q) { if (!faceKnown(phi, a, i, j, k)) q = 1e6f; });
  const Array3f u0 = u, v0 = v, w0 = w;
  MacExtrapolationWorkspace ws;
  const int band = 5;
  const std::size_t written = extrapolateMacVelocity(g, phi, band, u, v, w, ws);
  EXPECT_GT(written, 5000u);
  const Array3f* before[3] = {&u0, &v0, &w0};
  double worst = 0;
  int checked[3] = {0, 0, 0};
  forFaces(vel, [&](int a, int i, int j, int k, float& q) {
    if (faceKnown(phi, a, i, j, k)) { ASSERT_EQ(q, (*before[a])(i, j, k)); return; }  // known faces untouched
    const Vec3d p = facePos(g, a, i, j, k);
    const double d = n.dot(p - p0);
    if (d > (band - 1) * g.dx) return;
    // Upwind domain of dependence (as for the cell test above): exact only where it stays inside.
    const Vec3d ci = (p - g.origin) / g.dx;
    for (int e = 0; e < 3; ++e) {
      const double reach = (d + g.dx) / std::abs(n[e]) / g.dx;
      if (ci[e] - reach < 2 || ci[e] + reach > 30) return;
    }
    ++checked[a];
    worst = std::max(worst, std::abs(double(q) - lin(a, p)));
  });
  std::printf("[extrapolate] MAC, tilted plane, tangential linear velocity: max error %.2e over %d/%d/%d faces\n",
              worst, checked[0], checked[1], checked[2]);
  for (int a = 0; a < 3; ++a) EXPECT_GT(checked[a], 300);
  EXPECT_LT(worst, 1e-5);  // exact up to float rounding (|q| ~ 2)
}

TEST(ExtrapolateMac, AxisNormalSurfaceGivesClosestPointValue) {
  // Surface y = h; an arbitrary linear velocity (gradient with a normal part). The tangential components
  // and, when the top liquid v-face lies below the surface, v too take their value at the closest point
  // (x, h, z), exactly. When the surface is in the lower half of its cell, the top liquid v-face sits
  // above it (it is a face of a liquid cell, so known): v is then carried up from that face, y = its height.
  const GridShape g = cube(24, 0.05);
  const Vec3d grad[3] = {Vec3d(0.7, 1.3, -0.4), Vec3d(-0.2, 2.1, 0.5), Vec3d(0.9, -1.7, 0.3)};
  auto lin = [&](int a, const Vec3d& p) { return 0.5 * (a + 1) + grad[a].dot(p - g.origin); };
  for (const double frac : {0.2, 0.8}) {
    const double h = g.origin.y() + (11 + frac) * g.dx;
    Array3f phi, u, v, w;
    test::fill(g, phi, [&](const Vec3d& p) { return p.y() - h; });
    test::fillMac(g, u, v, w, [&](const Vec3d& p) { return Vec3d(lin(0, p), lin(1, p), lin(2, p)); });
    Array3f* vel[3] = {&u, &v, &w};
    forFaces(vel, [&](int a, int i, int j, int k, float& q) { if (!faceKnown(phi, a, i, j, k)) q = -3e5f; });
    MacExtrapolationWorkspace ws;
    extrapolateMacVelocity(g, phi, 4, u, v, w, ws);
    // Top liquid v-face: y = 11 dx (frac 0.2: below h) or 12 dx (frac 0.8: above h).
    const double topV = g.origin.y() + (frac < 0.5 ? 11 : 12) * g.dx;
    double worst = 0;
    int checked = 0;
    forFaces(vel, [&](int a, int i, int j, int k, float& q) {
      if (faceKnown(phi, a, i, j, k)) return;
      Vec3d p = facePos(g, a, i, j, k);
      if (p.y() - h > 3.5 * g.dx) return;
      p.y() = (a == 1 && frac > 0.5) ? topV : h;
      ++checked;
      worst = std::max(worst, std::abs(double(q) - lin(a, p)));
    });
    std::printf("[extrapolate] MAC, surface at %.1f of a cell: max error %.2e over %d faces\n", frac, worst, checked);
    EXPECT_GT(checked, 3 * 24 * 24 * 3);
    EXPECT_LT(worst, 1e-5);
  }
}

TEST(ExtrapolateMac, BandIsRespectedAndResultIsThreadIndependent) {
  const GridShape g = cube(30, 0.04);
  const Vec3d c = g.origin + Vec3d(0.6, 0.55, 0.6);
  Array3f phi, u0, v0, w0;
  test::fill(g, phi, [&](const Vec3d& p) { return (p - c).norm() - 0.35; });
  test::fillMac(g, u0, v0, w0, [&](const Vec3d& p) {
    return Vec3d(std::sin(7 * p.x()) + p.y(), p.z() * p.x(), std::cos(5 * p.y()));
  });
  auto run = [&](int threads, Array3f& u, Array3f& v, Array3f& w) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
    u = u0; v = v0; w = w0;
    MacExtrapolationWorkspace ws;
    return extrapolateMacVelocity(g, phi, 3, u, v, w, ws);
  };
  Array3f u1, v1, w1, u2, v2, w2;
  const std::size_t n1 = run(1, u1, v1, w1), n2 = run(2, u2, v2, w2);
  EXPECT_EQ(n1, n2);
  EXPECT_EQ(u1.data, u2.data);
  EXPECT_EQ(v1.data, v2.data);
  EXPECT_EQ(w1.data, w2.data);
  // Faces whose face phi exceeds the band keep their values; some inside it changed.
  Array3f* vel[3] = {&u1, &v1, &w1};
  const Array3f* orig[3] = {&u0, &v0, &w0};
  int beyond = 0, changed = 0;
  forFaces(vel, [&](int a, int i, int j, int k, float& q) {
    const double d = (facePos(g, a, i, j, k) - c).norm() - 0.35;
    if (d > 3 * g.dx + 0.02 * g.dx) { ++beyond; EXPECT_EQ(q, (*orig[a])(i, j, k)); }
    else if (q != (*orig[a])(i, j, k)) ++changed;
  });
  EXPECT_GT(beyond, 1000);
  EXPECT_GT(changed, 1000);
}

// ---- Extension into a region of cells ----

// A pillar of target cells through every layer of a planar liquid surface: the surface continues straight
// through it (the extension along the pillar's wall normals is exact for a plane normal to them).
TEST(ExtendIntoCells, PlaneContinuesStraightThroughAPillar) {
  const GridShape g = cube(24, 0.05);
  Array3f phi;
  fill(g, phi, [&](const Vec3d& p) { return p.y() - (g.origin.y() + 0.53); });
  const Array3f exact = phi;
  Array3u8 kinds;
  kinds.resize(g.nx, g.ny, g.nz, 0);
  std::size_t target = 0;
  for (int k = 9; k < 15; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 7; i < 12; ++i) { kinds(i, j, k) = 1; phi(i, j, k) = 1e3f; ++target; }
  CellExtensionWorkspace ws;
  EXPECT_EQ(extendIntoCells(g, kinds, 1, 1e3f, phi, ws), target);
  double worst = 0;
  for (std::size_t c = 0; c < phi.size(); ++c) worst = std::max(worst, double(std::abs(phi.data[c] - exact.data[c])));
  EXPECT_LT(worst, 1e-6);
}

// A block under a surface takes liquid in every cell, one above it air; cells outside the region keep
// their values, a region no path reaches keeps its own, and the result does not depend on the thread count.
TEST(ExtendIntoCells, SubmergedBlockHoldsLiquidDryBlockAirAndOthersAreUntouched) {
  const GridShape g = cube(20, 0.05);
  const double level = g.origin.y() + 0.5;
  Array3f phi0;
  fill(g, phi0, [&](const Vec3d& p) { return p.y() - level; });
  Array3u8 kinds;
  kinds.resize(g.nx, g.ny, g.nz, 0);
  auto block = [&](int j0, int j1) {
    for (int k = 6; k < 12; ++k)
      for (int j = j0; j < j1; ++j)
        for (int i = 5; i < 11; ++i) { kinds(i, j, k) = 1; phi0(i, j, k) = j0 < 10 ? 0.3f : -0.3f; }  // wrong phase
  };
  block(2, 7);    // submerged: the surface is at j = 10
  block(13, 18);  // dry
  auto run = [&](int threads) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
    Array3f phi = phi0;
    CellExtensionWorkspace ws;
    extendIntoCells(g, kinds, 1, 1e3f, phi, ws);
    return phi;
  };
  const Array3f phi = run(2);
  EXPECT_EQ(phi.data, run(1).data);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        if (!kinds(i, j, k)) { EXPECT_EQ(phi(i, j, k), phi0(i, j, k)); continue; }
        if (j < 10) EXPECT_LT(phi(i, j, k), 0.f) << i << " " << j << " " << k;
        else EXPECT_GT(phi(i, j, k), 0.f) << i << " " << j << " " << k;
      }
  // A tilted plane through a block inside the grid: a linear field, continued exactly.
  Array3f tilted;
  const Vec3d nrm = Vec3d(0.3, 1.0, -0.4).normalized();
  fill(g, tilted, [&](const Vec3d& p) { return nrm.dot(p - g.origin) - 0.45; });
  Array3f q = tilted;
  Array3u8 blockKinds;
  blockKinds.resize(g.nx, g.ny, g.nz, 0);
  for (int k = 4; k < 15; ++k)
    for (int j = 3; j < 17; ++j)
      for (int i = 5; i < 13; ++i) { blockKinds(i, j, k) = 1; q(i, j, k) = -7.f; }
  {
    CellExtensionWorkspace ws;
    extendIntoCells(g, blockKinds, 1, 1e3f, q, ws);
  }
  double worst = 0;
  for (std::size_t c = 0; c < q.size(); ++c) worst = std::max(worst, double(std::abs(q.data[c] - tilted.data[c])));
  std::printf("[extend into cells] tilted plane through a 8 x 14 x 11 block: worst error %.2e dx\n", worst / g.dx);
  EXPECT_LT(worst, 1e-4 * g.dx);
  // Every cell a target: nothing is known, nothing is written.
  Array3u8 all;
  all.resize(g.nx, g.ny, g.nz, 1);
  q = phi0;
  CellExtensionWorkspace ws;
  EXPECT_EQ(extendIntoCells(g, all, 1, 1e3f, q, ws), 0u);
  EXPECT_EQ(q.data, phi0.data);
}

// A block whose underside is two cells below a free surface, and the liquid under it pushed down at
// 0.5 m/s (what a body driving into a pool does to the liquid it meets), the block's cells extended again
// after every step as liquid_in_solids does. With the block's cells marked for the constant extension the
// column under it stays liquid: the advection's upwind stencil reads the block's cells, which hold the
// liquid's value. With the linear extension the block carries the plane of the surface through it, the
// surface in the column moves down with the liquid and reaches the cells under the block (the falling
// body's air gap, 2026-12-23); the test shows both.
TEST(ExtendIntoCells, LiquidPushedAwayFromAMovingBlockStaysLiquid) {
  const GridShape g = cube(24, 0.05);
  const double level = g.origin.y() + 0.6;  // between rows 11 and 12
  Array3f phi0;
  fill(g, phi0, [&](const Vec3d& p) { return p.y() - level; });
  Array3u8 kinds;
  kinds.resize(g.nx, g.ny, g.nz, 0);
  for (int k = 8; k < 16; ++k)
    for (int j = 10; j < 16; ++j)
      for (int i = 8; i < 16; ++i) kinds(i, j, k) = 1;
  Array3f u, v, w;
  u.resize(g.nx + 1, g.ny, g.nz, 0.0f);
  v.resize(g.nx, g.ny + 1, g.nz, 0.0f);
  w.resize(g.nx, g.ny, g.nz + 1, 0.0f);
  for (int k = 8; k < 16; ++k)
    for (int j = 0; j <= 10; ++j)
      for (int i = 8; i < 16; ++i) v(i, j, k) = -0.5f;
  auto wettest = [&](const Array3u8* constant) {
    Array3f phi = phi0;
    CellExtensionWorkspace ext;
    LevelSetWorkspace ls;
    extendIntoCells(g, kinds, 1, 1e3f, phi, ext, constant);
    for (int step = 0; step < 15; ++step) {  // 0.3 s: the liquid moves three cells
      advectLevelSet(g, u, v, w, 0.02, phi, ls);
      extendIntoCells(g, kinds, 1, 1e3f, phi, ext, constant);
    }
    float most = -1e9f;
    for (int k = 9; k < 15; ++k)
      for (int j = 1; j < 10; ++j)
        for (int i = 9; i < 15; ++i) most = std::max(most, phi(i, j, k));
    return most;
  };
  const float constant = wettest(&kinds), linear = wettest(nullptr);
  std::printf("[extend into cells] under a block pushing the liquid down: largest phi %.3f dx with the constant "
              "extension, %.3f dx with the linear one (liquid < 0)\n",
              constant / g.dx, linear / g.dx);
  EXPECT_LT(constant, 0.0f);
  EXPECT_GT(linear, 0.0f);  // what the constant extension is there for
  // The wall layer holds its known neighbours' mean: a cell of the underside away from the block's edges
  // takes the value of the liquid right below it.
  Array3f phi = phi0;
  CellExtensionWorkspace ext;
  extendIntoCells(g, kinds, 1, 1e3f, phi, ext, &kinds);
  for (int k = 9; k < 15; ++k)
    for (int i = 9; i < 15; ++i) EXPECT_FLOAT_EQ(phi(i, 10, k), phi(i, 9, k)) << i << " " << k;
}

}  // namespace
}  // namespace mb
