// The solids' sparse material-space background grid (engine/mesh/material_grid.h): the band holds the
// exact clamped distance, moves with the interface, evolves at the analytic speed, costs O(boundary),
// fills from a nodal mesh field exactly for linear fields, and node ids survive remeshing.
#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>

#include "engine/mesh/material_grid.h"
#include "engine/mesh/node_transfer.h"
#include "engine/mesh/tet_mesh.h"

namespace mb {
namespace {

constexpr double kDx = 0.01;

// A sphere of radius r (m) centred in a box of n^3 lattice points of spacing kDx.
struct Sphere {
  int n;
  double r;
  Vec3d c() const { return Vec3d::Constant(0.5 * (n - 1) * kDx); }
  double dist(const Vec3i& l) const { return (l.cast<double>() * kDx - c()).norm() - r; }
};

MaterialGrid sphereGrid(const Sphere& s, float band) {
  MaterialGrid g;
  buildMaterialGrid(Vec3i::Constant(s.n), kDx, band, [&](const Vec3i& l) { return s.dist(l); }, g);
  return g;
}

TEST(MaterialGrid, BandHoldsTheClampedDistanceAndOnlyTheSignElsewhere) {
  const Sphere s{80, 0.25};
  const float band = float(6 * kDx);
  const MaterialGrid g = sphereGrid(s, band);
  for (int k = 0; k < s.n; ++k)
    for (int j = 0; j < s.n; ++j)
      for (int i = 0; i < s.n; ++i) {
        const Vec3i l(i, j, k);
        const float exact = std::clamp(float(s.dist(l)), -band, band);
        ASSERT_EQ(g.at(l), exact) << i << " " << j << " " << k;  // bit-exact, band or background
      }
  // Only tiles the boundary passes hold values: far fewer than the box's 1000 tiles.
  EXPECT_LT(g.tileCount(), 400u);
  EXPECT_GT(g.tileCount(), 100u);
}

TEST(MaterialGrid, BandCostGrowsWithTheBoundaryNotTheVolume) {
  // Doubling the resolution multiplies the surface (in points) by 4 and the volume by 8: the band's
  // points follow the surface.
  std::size_t pts[2];
  double surface[2];
  for (int q = 0; q < 2; ++q) {
    const int n = 64 << q;
    const double dx = kDx / (1 << q);
    MaterialGrid g;
    const Vec3d c = Vec3d::Constant(0.5 * (n - 1) * dx);
    buildMaterialGrid(Vec3i::Constant(n), dx, float(6 * dx), [&](const Vec3i& l) { return (l.cast<double>() * dx - c).norm() - 0.2; }, g);
    pts[q] = g.pointCount();
    surface[q] = 4 * M_PI * 0.2 * 0.2 / (dx * dx);
  }
  const double ratio = double(pts[1]) / double(pts[0]);
  std::printf("band points %zu -> %zu (x%.2f), surface points %.0f -> %.0f\n", pts[0], pts[1], ratio, surface[0], surface[1]);
  EXPECT_NEAR(ratio, 4.0, 0.8);  // tile granularity makes it slightly off 4; a dense grid gives 8
}

TEST(MaterialGrid, UniformMeltingOfASphereMovesTheFrontAtTheSpeed) {
  // phi_t = S |grad phi| with S uniform: a sphere of radius r shrinks to r - S t. WENO5 on a distance
  // function is accurate to a small fraction of a cell; reinitialization moves the band with it.
  const Sphere s{48, 0.16};
  const float band = float(6 * kDx);
  MaterialGrid g = sphereGrid(s, band);
  MaterialGridWorkspace ws;
  const double S = 0.5, dt = 0.01;  // 0.5 cells per step
  for (int step = 0; step < 12; ++step) {
    std::vector<float> speed(g.pointCount(), float(S));
    evolveBandNormalSpeed(g, speed, kDx, dt, ws);
    reinitializeBand(g, kDx, ws);
  }
  const double r = s.r - S * 12 * dt;  // 0.10 m: the front moved 6 cells
  double worst = 0;
  for (std::size_t i = 0; i < g.pointCount(); ++i) {
    const Vec3i l = g.pointCoord(i);
    if (!g.inBox(l)) continue;
    const double exact = (l.cast<double>() * kDx - s.c()).norm() - r;
    if (std::abs(exact) < 1.5 * kDx) worst = std::max(worst, std::abs(g.values[i] - exact));
  }
  std::printf("front error after 6 cells of motion: %.3f cells\n", worst / kDx);
  EXPECT_LT(worst, 0.25 * kDx);
  // Everything within the band of the new front holds values: nothing is missing inside.
  for (int k = 0; k < s.n; ++k)
    for (int j = 0; j < s.n; ++j)
      for (int i = 0; i < s.n; ++i) {
        const Vec3i l(i, j, k);
        const double exact = (l.cast<double>() * kDx - s.c()).norm() - r;
        if (std::abs(exact) < 4 * kDx) ASSERT_GE(g.find(l), 0) << i << " " << j << " " << k;
        else if (exact < -band - kDx) ASSERT_EQ(g.at(l), -band);
        else if (exact > band + kDx) ASSERT_EQ(g.at(l), band);
      }
}

TEST(MaterialGrid, ShiftThenResweepKeepsTheExactPartAndRebuildsTheRest) {
  const Sphere s{72, 0.25};
  const float band = float(6 * kDx);
  MaterialGrid g = sphereGrid(s, band);
  MaterialGridWorkspace ws;
  const float add = float(2 * kDx);
  shiftBand(g, add);
  const MaterialGrid before = g;
  reinitializeBand(g, kDx, ws, band - add);
  // The points still exact (|phi| < band - add) are untouched bit for bit; the rest are first-order
  // distances to the shrunken sphere.
  double worst = 0;
  for (int k = 0; k < s.n; ++k)
    for (int j = 0; j < s.n; ++j)
      for (int i = 0; i < s.n; ++i) {
        const Vec3i l(i, j, k);
        const float b = before.at(l), a = g.at(l);
        if (std::abs(b) < band - add) ASSERT_EQ(a, b);
        const double exact = std::clamp(s.dist(l) + add, -double(band), double(band));
        worst = std::max(worst, std::abs(a - exact));
      }
  std::printf("re-swept band error %.3f cells\n", worst / kDx);
  EXPECT_LT(worst, 0.5 * kDx);
}

TEST(MaterialGrid, ResultsAreTheSameAtOneAndTwoThreads) {
  const Sphere s{40, 0.12};
  std::vector<float> out[2];
  for (int t = 1; t <= 2; ++t) {
    tbb::task_arena arena(t);
    arena.execute([&] {
      MaterialGrid g = sphereGrid(s, float(6 * kDx));
      MaterialGridWorkspace ws;
      for (int step = 0; step < 2; ++step) {
        std::vector<float> speed(g.pointCount());
        for (std::size_t i = 0; i < speed.size(); ++i) speed[i] = float(0.2 + 0.3 * g.pointCoord(i).x() / s.n);
        evolveBandNormalSpeed(g, speed, kDx, 0.02, ws);
        reinitializeBand(g, kDx, ws);
      }
      out[t - 1] = g.values;
    });
  }
  EXPECT_EQ(out[0], out[1]);
}

// A red-green mesh of the sphere built from the band, as the solid systems build it.
TetMesh sphereMesh(const MaterialGrid& g, BccLattice& lat) {
  lat.origin = Vec3d::Zero();
  lat.maxDepth = 2;
  lat.h0 = 8 * kDx;
  lat.cells = Vec3i::Constant((g.dims.x() - 1) / 8);
  return buildTetMesh(lat, [&](const Vec3d& p) {
    const Vec3d q = p / kDx;
    return double(g.atClamped(Vec3i(int(std::lround(q.x())), int(std::lround(q.y())), int(std::lround(q.z())))));
  });
}

TEST(MaterialGrid, FillFromMeshIsExactForALinearFieldAndCopiesNodes) {
  const Sphere s{65, 0.2};
  const float band = float(12 * kDx);
  const MaterialGrid g = sphereGrid(s, band);
  BccLattice lat;
  const TetMesh mesh = sphereMesh(g, lat);
  ASSERT_GT(mesh.tetCount(), 1000u);
  auto linear = [](const Vec3d& x) { return 300.0 + 40.0 * x.x() - 25.0 * x.y() + 10.0 * x.z(); };
  std::vector<float> T(mesh.nodeCount());
  for (std::size_t v = 0; v < T.size(); ++v) T[v] = float(linear(lat.position(mesh.nodeLattice[v])));
  const float lo = *std::min_element(T.begin(), T.end()), hi = *std::max_element(T.begin(), T.end());
  std::vector<float> out;
  MaterialGridWorkspace ws;
  fillBandFromMesh(g, mesh, T, -1.0f, out, ws);
  ASSERT_EQ(out.size(), g.pointCount());
  // Mesh nodes: bit-exact copies.
  for (std::size_t v = 0; v < mesh.nodeCount(); ++v) ASSERT_EQ(out[std::size_t(g.find(mesh.nodeLattice[v]))], T[v]);
  // Band points inside elements (known == 1): barycentric interpolation reproduces the linear field.
  std::size_t inside = 0, insideInterp = 0, interp = 0, extrap = 0;
  double worst = 0;
  for (std::size_t i = 0; i < out.size(); ++i) {
    const Vec3i l = g.pointCoord(i);
    if (!g.inBox(l)) continue;
    ASSERT_GT(ws.known[i], 0) << "every band point is filled";
    if (ws.known[i] == 1) {
      ++interp;
      worst = std::max(worst, std::abs(out[i] - linear(lat.position(l))));
    } else {
      ++extrap;
      // Averages of filled neighbours: a maximum principle bounds them by the nodal values.
      EXPECT_GE(out[i], lo);
      EXPECT_LE(out[i], hi);
    }
    if (g.values[i] < 0) {
      ++inside;
      if (ws.known[i] == 1) ++insideInterp;
    }
  }
  std::printf("%zu band points interpolated (%zu inside the solid), %zu extrapolated; worst error %.2e K\n",
              interp, inside, extrap, worst);
  EXPECT_LT(worst, 1e-4);
  EXPECT_GT(extrap, 0u);
  // Solid points lie in elements, but for a few just inside a convex surface (the linear interpolant
  // of a convex distance lies above it) every node of the covering element is outside and it was dropped.
  EXPECT_GT(double(insideInterp), 0.99 * double(inside));
}

TEST(NodeIds, SurvivorsKeepTheirIdAndNewNodesTakeFreshOnes) {
  const Sphere s{65, 0.2};
  MaterialGrid g = sphereGrid(s, float(12 * kDx));
  BccLattice lat;
  const TetMesh a = sphereMesh(g, lat);
  std::vector<std::int64_t> idsA(a.nodeCount());
  for (std::size_t i = 0; i < idsA.size(); ++i) idsA[i] = std::int64_t(i);
  std::int64_t next = std::int64_t(idsA.size());
  shiftBand(g, float(3 * kDx));  // the sphere shrinks by 3 cells: some nodes go, some appear
  const TetMesh b = sphereMesh(g, lat);
  const NodeTransfer tr = makeNodeTransfer(a, b);
  std::vector<std::int64_t> idsB;
  assignNodeIds(tr, idsA, next, idsB);
  ASSERT_EQ(idsB.size(), b.nodeCount());
  std::set<std::int64_t> unique(idsB.begin(), idsB.end());
  EXPECT_EQ(unique.size(), idsB.size()) << "ids are unique";
  std::map<std::uint64_t, int> oldAt;
  for (std::size_t j = 0; j < a.nodeCount(); ++j) oldAt[latticeKey(a.nodeLattice[j])] = int(j);
  std::size_t survivors = 0, fresh = 0;
  for (std::size_t i = 0; i < b.nodeCount(); ++i) {
    // Survivors are the new nodes at an old node's lattice point.
    const auto it = oldAt.find(latticeKey(b.nodeLattice[i]));
    const int old = it == oldAt.end() ? -1 : it->second;
    if (old >= 0) {
      ++survivors;
      ASSERT_EQ(idsB[i], idsA[std::size_t(old)]);
    } else {
      ++fresh;
      ASSERT_GE(idsB[i], std::int64_t(a.nodeCount()));
    }
  }
  EXPECT_GT(survivors, 100u);
  EXPECT_GT(fresh, 10u);
  EXPECT_EQ(next, std::int64_t(a.nodeCount() + fresh));
}

}  // namespace
}  // namespace mb
