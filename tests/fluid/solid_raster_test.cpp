// Solids on the MAC grid (engine/fluid/solid_raster.h): the cells inside a closed triangle surface against
// the analytic shape it approximates, a surface whose vertices and faces lie exactly on cell-centre lines,
// the faces a sheet crosses, the same results at 1 and 2 threads, and barycentric coordinates in a tet.
#include "engine/fluid/solid_raster.h"

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <cmath>
#include <cstdio>
#include <numbers>

namespace mb {
namespace {

struct Surface {
  std::vector<Vec3f> v;
  std::vector<std::array<int, 3>> t;
};

// A UV sphere, outward counter-clockwise triangles, closed (poles shared).
Surface uvSphere(const Vec3d& c, double r, int rings, int segments) {
  Surface s;
  s.v.push_back((c + Vec3d(0, r, 0)).cast<float>());
  for (int i = 1; i < rings; ++i) {
    const double th = std::numbers::pi * i / rings;
    for (int j = 0; j < segments; ++j) {
      const double ph = 2 * std::numbers::pi * j / segments;
      s.v.push_back((c + r * Vec3d(std::sin(th) * std::cos(ph), std::cos(th), std::sin(th) * std::sin(ph))).cast<float>());
    }
  }
  s.v.push_back((c + Vec3d(0, -r, 0)).cast<float>());
  const int south = int(s.v.size()) - 1;
  auto at = [&](int ring, int seg) { return 1 + (ring - 1) * segments + (seg % segments); };
  for (int j = 0; j < segments; ++j) s.t.push_back({0, at(1, j + 1), at(1, j)});
  for (int i = 1; i < rings - 1; ++i)
    for (int j = 0; j < segments; ++j) {
      s.t.push_back({at(i, j), at(i, j + 1), at(i + 1, j + 1)});
      s.t.push_back({at(i, j), at(i + 1, j + 1), at(i + 1, j)});
    }
  for (int j = 0; j < segments; ++j) s.t.push_back({south, at(rings - 1, j), at(rings - 1, j + 1)});
  return s;
}

// An axis-aligned box [lo, hi] as 12 outward triangles.
Surface box(const Vec3d& lo, const Vec3d& hi) {
  Surface s;
  for (int k = 0; k < 8; ++k) s.v.push_back(Vec3d(k & 1 ? hi.x() : lo.x(), k & 2 ? hi.y() : lo.y(), k & 4 ? hi.z() : lo.z()).cast<float>());
  const int q[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& f : q) {
    s.t.push_back({f[0], f[1], f[2]});
    s.t.push_back({f[0], f[2], f[3]});
  }
  return s;
}

GridShape grid(int n, double dx) {
  GridShape g;
  g.nx = g.ny = g.nz = n;
  g.dx = dx;
  return g;
}

TEST(SolidRaster, SphereCellsMatchTheAnalyticSphere) {
  const GridShape g = grid(40, 0.025);
  const Vec3d c(0.51, 0.49, 0.503);
  const double r = 0.3;
  const Surface s = uvSphere(c, r, 64, 128);
  std::vector<std::uint32_t> cells;
  std::vector<LineCrossing> scratch;
  insideCells(g, s.v, s.t, cells, scratch);
  std::vector<std::uint8_t> mark(g.cellCount(), 0);
  for (auto i : cells) mark[i] = 1;
  // The facets lie within about r (1 - cos(pi / 64)) inside the sphere: centres farther than twice that
  // from it must be classified exactly.
  const double slack = 2 * r * (1 - std::cos(std::numbers::pi / 64)) + 1e-6;
  int wrong = 0;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double d = (g.cellCenter(i, j, k) - c).norm() - r;
        const bool in = mark[std::size_t(i) + 40 * (std::size_t(j) + 40 * std::size_t(k))];
        if ((d < -slack && !in) || (d > 0 && in)) ++wrong;
      }
  EXPECT_EQ(wrong, 0);
  const double vol = double(cells.size()) * g.dx * g.dx * g.dx, exact = 4.0 / 3.0 * std::numbers::pi * r * r * r;
  std::printf("sphere: %zu cells, volume %.5f vs %.5f (%.2f%%)\n", cells.size(), vol, exact, 100 * (vol / exact - 1));
  EXPECT_NEAR(vol / exact, 1.0, 0.02);
  for (std::size_t i = 1; i < cells.size(); ++i) ASSERT_LT(cells[i - 1], cells[i]);
}

TEST(SolidRaster, BoxWithFacesOnCellCentreLinesIsCountedOnce) {
  // Box corners exactly at cell centres: its edges and vertices lie on cell-centre lines, where an
  // unperturbed ray would count a crossing twice or not at all.
  const GridShape g = grid(16, 0.1);
  const Surface s = box(Vec3d(0.35, 0.25, 0.45), Vec3d(1.15, 0.95, 1.05));
  std::vector<std::uint32_t> cells;
  std::vector<LineCrossing> scratch;
  insideCells(g, s.v, s.t, cells, scratch);
  std::vector<std::uint8_t> mark(g.cellCount(), 0);
  for (auto i : cells) mark[i] = 1;
  int wrong = 0;
  for (int k = 0; k < 16; ++k)
    for (int j = 0; j < 16; ++j)
      for (int i = 0; i < 16; ++i) {
        const Vec3d p = g.cellCenter(i, j, k);
        const bool strictlyIn = p.x() > 0.36 && p.x() < 1.14 && p.y() > 0.26 && p.y() < 0.94 && p.z() > 0.46 && p.z() < 1.04;
        const bool out = p.x() < 0.34 || p.x() > 1.16 || p.y() < 0.24 || p.y() > 0.96 || p.z() < 0.44 || p.z() > 1.06;
        const bool in = mark[std::size_t(i) + 16 * (std::size_t(j) + 16 * std::size_t(k))];
        if ((strictlyIn && !in) || (out && in)) ++wrong;
      }
  EXPECT_EQ(wrong, 0);
  // Interior 7 x 6 x 5 cells plus at most the boundary layer centres (on the faces), never more.
  EXPECT_GE(cells.size(), 7u * 6u * 5u);
  EXPECT_LE(cells.size(), 9u * 8u * 7u);
}

TEST(SolidRaster, SheetCrossesOneLayerOfFaces) {
  const GridShape g = grid(12, 1.0 / 12);
  // A sheet at z = 0.43 across the whole domain (beyond its sides), as two triangles.
  Surface s;
  s.v = {Vec3f(-0.1f, -0.1f, 0.43f), Vec3f(1.1f, -0.1f, 0.43f), Vec3f(1.1f, 1.1f, 0.43f), Vec3f(-0.1f, 1.1f, 0.43f)};
  s.t = {{0, 1, 2}, {0, 2, 3}};
  std::vector<FaceHit> hits;
  std::vector<LineCrossing> scratch;
  crossedFaces(g, 2, s.v, s.t, hits, scratch);
  ASSERT_EQ(hits.size(), 144u);
  // z = 0.43 lies between centres k = 4 (0.375) and k = 5 (0.458): face k = 5 of the (12, 12, 13) layout.
  for (const FaceHit& h : hits) EXPECT_EQ(h.face / (12 * 12), 5u);
  crossedFaces(g, 0, s.v, s.t, hits, scratch);
  EXPECT_TRUE(hits.empty());
  crossedFaces(g, 1, s.v, s.t, hits, scratch);
  EXPECT_TRUE(hits.empty());
}

TEST(SolidRaster, CrossingsAreTheSameAtOneAndTwoThreads) {
  const GridShape g = grid(48, 1.0 / 48);
  const Surface s = uvSphere(Vec3d(0.5, 0.5, 0.5), 0.37, 48, 96);
  std::vector<LineCrossing> a, b;
  tbb::task_arena(1).execute([&] { lineCrossings(g, 1, s.v, s.t, a); });
  tbb::task_arena(2).execute([&] { lineCrossings(g, 1, s.v, s.t, b); });
  ASSERT_EQ(a.size(), b.size());
  ASSERT_GT(a.size(), 1000u);
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].line, b[i].line);
    EXPECT_EQ(a[i].s, b[i].s);
    EXPECT_EQ(a[i].triangle, b[i].triangle);
  }
  // A closed surface: every line crosses it an even number of times, half of them each way.
  int sum = 0;
  for (const LineCrossing& x : a) sum += x.sign;
  EXPECT_EQ(sum, 0);
}

TEST(SolidRaster, TetBarycentricReproducesThePoint) {
  const Vec3d a(0.1, 0.2, 0.3), b(1.0, 0.1, 0.2), c(0.3, 1.1, 0.0), d(0.2, 0.3, 0.9);
  const Vec3d p = 0.1 * a + 0.2 * b + 0.3 * c + 0.4 * d;
  std::array<double, 4> w;
  ASSERT_TRUE(tetBarycentric(a, b, c, d, p, w));
  EXPECT_NEAR(w[0], 0.1, 1e-12);
  EXPECT_NEAR(w[1], 0.2, 1e-12);
  EXPECT_NEAR(w[2], 0.3, 1e-12);
  EXPECT_NEAR(w[3], 0.4, 1e-12);
  EXPECT_FALSE(tetBarycentric(a, b, c, a, p, w));  // a flat (degenerate) tet
}

}  // namespace
}  // namespace mb
