// Checks of the advection tools: exactness on fields the schemes must reproduce (constants, linear
// fields under constant flow), the accuracy gain of MacCormack, the limiter, and thread independence.
#include "engine/fluid/advection.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>

#include "engine/grid/interpolate.h"

namespace mb {
namespace {

struct Mac {
  Array3f u, v, w;
  explicit Mac(const GridShape& g) {
    u.resize(g.nx + 1, g.ny, g.nz);
    v.resize(g.nx, g.ny + 1, g.nz);
    w.resize(g.nx, g.ny, g.nz + 1);
  }
  void fill(const Vec3d& c) {
    std::fill(u.data.begin(), u.data.end(), float(c.x()));
    std::fill(v.data.begin(), v.data.end(), float(c.y()));
    std::fill(w.data.begin(), w.data.end(), float(c.z()));
  }
};

GridShape cube(int n, double dx) {
  GridShape g;
  g.nx = g.ny = g.nz = n;
  g.dx = dx;
  g.origin = Vec3d(-0.3, 0.1, 0.2);  // a non-zero origin, so world/index conversions are exercised
  return g;
}

template <class F>
void fillCells(const GridShape& g, Array3f& q, F f) {
  q.resize(g.nx, g.ny, g.nz);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) q(i, j, k) = float(f(g.cellCenter(i, j, k)));
}

const AdvectionScheme kSchemes[] = {AdvectionScheme::SemiLagrangian, AdvectionScheme::MacCormack};

TEST(Advection, UniformScalarStaysUniformExactly) {
  const GridShape g = cube(20, 0.05);
  Mac m(g);
  m.fill(Vec3d(0.7, -0.3, 0.45));
  Array3f q, out, scratch;
  fillCells(g, q, [](const Vec3d&) { return 2.5; });
  for (AdvectionScheme s : kSchemes) {
    advectScalar(g, m.u, m.v, m.w, 0.06, s, q, out, scratch, 2.5f);
    for (float x : out.data) ASSERT_EQ(x, 2.5f);
  }
}

TEST(Advection, LinearFieldUnderConstantFlowIsExact) {
  const GridShape g = cube(24, 0.1);
  Mac m(g);
  const Vec3d vel(0.8, -0.5, 0.3);
  m.fill(vel);
  const double dt = 0.17;  // 1.36 cells in x
  const Vec3d b(0.3, -0.7, 0.45);
  auto f = [&](const Vec3d& p) { return 1.0 + b.dot(p); };
  Array3f q, out, scratch;
  fillCells(g, q, f);
  for (AdvectionScheme s : kSchemes) {
    advectScalar(g, m.u, m.v, m.w, dt, s, q, out, scratch, 0.f);
    double maxErr = 0;
    // Away from the boundary (the backtrace and MacCormack's reverse trace stay inside).
    for (int k = 3; k < g.nz - 3; ++k)
      for (int j = 3; j < g.ny - 3; ++j)
        for (int i = 3; i < g.nx - 3; ++i)
          maxErr = std::max(maxErr, std::abs(out(i, j, k) - f(g.cellCenter(i, j, k) - dt * vel)));
    EXPECT_LT(maxErr, 1e-5) << "scheme " << int(s);
  }
}

// The generic path (any sample offset): a node array and an x-face array, linear field, constant flow.
TEST(Advection, LinearNodeAndFaceFieldsUnderConstantFlowAreExact) {
  const GridShape g = cube(20, 0.1);
  Mac m(g);
  const Vec3d vel(-0.6, 0.4, 0.7);
  m.fill(vel);
  const double dt = 0.2;
  const Vec3d b(0.5, 0.2, -0.35);
  auto f = [&](const Vec3d& p) { return 2.0 + b.dot(p); };
  struct Case { SampleOffset off; int ex, ey, ez; };
  for (const Case& c : {Case{SampleOffset{0.f, 0.f, 0.f}, 1, 1, 1}, Case{SampleOffset{0.f, 0.5f, 0.5f}, 1, 0, 0}}) {
    Array3f q, out, scratch;
    q.resize(g.nx + c.ex, g.ny + c.ey, g.nz + c.ez);
    auto pos = [&](int i, int j, int k) -> Vec3d {
      return g.origin + g.dx * Vec3d(i + c.off.x, j + c.off.y, k + c.off.z);
    };
    for (int k = 0; k < q.nz; ++k)
      for (int j = 0; j < q.ny; ++j)
        for (int i = 0; i < q.nx; ++i) q(i, j, k) = float(f(pos(i, j, k)));
    for (AdvectionScheme s : kSchemes) {
      advectField(g, m.u, m.v, m.w, dt, s, c.off, q, out, scratch, 0.f);
      ASSERT_TRUE(out.sameShape(q));
      double maxErr = 0;
      for (int k = 3; k < q.nz - 3; ++k)
        for (int j = 3; j < q.ny - 3; ++j)
          for (int i = 3; i < q.nx - 3; ++i)
            maxErr = std::max(maxErr, std::abs(out(i, j, k) - f(pos(i, j, k) - dt * vel)));
      EXPECT_LT(maxErr, 1e-5) << "scheme " << int(s) << " offset " << c.off.x << "," << c.off.y;
    }
  }
}

TEST(Advection, OutsideValueFlowsInThroughTheInflowSide) {
  const GridShape g = cube(16, 0.1);
  Mac m(g);
  m.fill(Vec3d(1.0, 0, 0));
  Array3f q, out, scratch;
  fillCells(g, q, [](const Vec3d&) { return 1.0; });
  for (AdvectionScheme s : kSchemes) {
    advectScalar(g, m.u, m.v, m.w, 0.25, s, q, out, scratch, 7.f);  // 2.5 cells per step
    for (int k = 0; k < g.nz; ++k)
      for (int j = 0; j < g.ny; ++j) {
        EXPECT_EQ(out(0, j, k), 7.f);  // departure x = 0.5 - 2.5 < 0: outside
        EXPECT_EQ(out(1, j, k), 7.f);  // 1.5 - 2.5 < 0
        EXPECT_EQ(out(3, j, k), 1.f);  // 3.5 - 2.5 = 1 cell inside
      }
  }
}

// A Gaussian bump translated 8 cells in 20 steps: MacCormack's error must be well below SL's.
TEST(Advection, MacCormackIsMoreAccurateOnASmoothBump) {
  const GridShape g = cube(40, 1.0 / 40);
  Mac m(g);
  const Vec3d vel(0.5, 0.3, 0.2);
  m.fill(vel);
  const Vec3d c0 = g.origin + Vec3d(0.3, 0.35, 0.4);
  const double sigma = 3.0 * g.dx;
  auto bump = [&](const Vec3d& p, const Vec3d& c) { return std::exp(-(p - c).squaredNorm() / (2 * sigma * sigma)); };
  const int steps = 20;
  const double dt = 8.0 * g.dx / vel.norm() / steps;
  double err[2];
  for (int si = 0; si < 2; ++si) {
    Array3f q, out, scratch;
    fillCells(g, q, [&](const Vec3d& p) { return bump(p, c0); });
    for (int n = 0; n < steps; ++n) {
      advectScalar(g, m.u, m.v, m.w, dt, kSchemes[si], q, out, scratch, 0.f);
      std::swap(q, out);
    }
    const Vec3d c1 = c0 + steps * dt * vel;
    double e2 = 0;
    for (int k = 0; k < g.nz; ++k)
      for (int j = 0; j < g.ny; ++j)
        for (int i = 0; i < g.nx; ++i) {
          const double d = q(i, j, k) - bump(g.cellCenter(i, j, k), c1);
          e2 += d * d;
        }
    err[si] = std::sqrt(e2 / double(g.cellCount()));
  }
  const double ratio = err[1] / err[0];
  std::printf("bump L2 error: SL %.3e, MacCormack %.3e, ratio %.3f\n", err[0], err[1], ratio);
  EXPECT_LT(ratio, 0.5);
}

// A discontinuous box advected by a non-uniform rotational flow: the limited MacCormack result stays
// within the initial bounds [0, 1] (no new extrema), and it does move the box.
TEST(Advection, LimiterCreatesNoNewExtrema) {
  const GridShape g = cube(32, 1.0 / 32);
  Mac m(g);
  const Vec3d c = g.origin + Vec3d::Constant(0.5);
  // Solid rotation about z plus a shear in z: face velocities from the analytic field.
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i <= g.nx; ++i) m.u(i, j, k) = float(-(g.origin.y() + (j + 0.5) * g.dx - c.y()));
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j <= g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) m.v(i, j, k) = float(g.origin.x() + (i + 0.5) * g.dx - c.x());
  for (int k = 0; k <= g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) m.w(i, j, k) = float(0.3 * std::sin(6.0 * (i + 0.5) * g.dx));
  Array3f q, out, scratch;
  fillCells(g, q, [&](const Vec3d& p) {
    const Vec3d d = p - c - Vec3d(0.15, 0, 0);
    return (std::abs(d.x()) < 0.1 && std::abs(d.y()) < 0.1 && std::abs(d.z()) < 0.1) ? 1.0 : 0.0;
  });
  const Array3f q0 = q;
  for (int n = 0; n < 10; ++n) {
    advectScalar(g, m.u, m.v, m.w, 0.05, AdvectionScheme::MacCormack, q, out, scratch, 0.f);
    std::swap(q, out);
    const auto [lo, hi] = std::minmax_element(q.data.begin(), q.data.end());
    ASSERT_GE(*lo, 0.f);
    ASSERT_LE(*hi, 1.f);
  }
  double moved = 0;
  for (std::size_t n = 0; n < q.size(); ++n) moved += std::abs(q.data[n] - q0.data[n]);
  EXPECT_GT(moved, 50.0);  // the box did move (hundreds of cells changed)
}

TEST(Advection, BitIdenticalAtOneAndTwoThreads) {
  const GridShape g = cube(28, 0.04);
  Mac m(g);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i <= g.nx; ++i) m.u(i, j, k) = float(std::sin(0.3 * j + 0.1 * k));
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j <= g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) m.v(i, j, k) = float(std::cos(0.2 * i - 0.25 * k));
  for (int k = 0; k <= g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) m.w(i, j, k) = float(0.5 * std::sin(0.4 * i + 0.3 * j));
  Array3f q;
  fillCells(g, q, [](const Vec3d& p) { return std::sin(9 * p.x()) * std::cos(7 * p.y()) + p.z(); });
  for (AdvectionScheme s : kSchemes) {
    Array3f out[2], scratch;
    for (int t = 0; t < 2; ++t) {
      tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(t + 1));
      advectScalar(g, m.u, m.v, m.w, 0.03, s, q, out[t], scratch, 0.f);
    }
    EXPECT_EQ(0, std::memcmp(out[0].ptr(), out[1].ptr(), out[0].size() * sizeof(float)));
  }
}

// Several fields through one shared trace (advectCellScalars) must give exactly what one advectScalar call
// per field gives, at 1 and 2 threads. The grid's x size is not a multiple of 8 (the SIMD rows' scalar
// tails run too) and the flow is fast enough that departure points leave the box (outside values).
TEST(Advection, SharedTraceMatchesOneFieldAtATimeBitForBit) {
  GridShape g;
  g.nx = 27; g.ny = 20; g.nz = 19;
  g.dx = 0.05;
  Mac m(g);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i <= g.nx; ++i) m.u(i, j, k) = float(1.5 * std::sin(0.3 * j + 0.1 * k) + 0.4);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j <= g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) m.v(i, j, k) = float(std::cos(0.2 * i - 0.25 * k) - 0.3);
  for (int k = 0; k <= g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) m.w(i, j, k) = float(0.8 * std::sin(0.4 * i + 0.3 * j));
  Array3f q[3];
  fillCells(g, q[0], [](const Vec3d& p) { return std::sin(9 * p.x()) * std::cos(7 * p.y()) + p.z(); });
  fillCells(g, q[1], [](const Vec3d& p) { return 300 + 50 * std::exp(-10 * p.squaredNorm()); });
  fillCells(g, q[2], [](const Vec3d& p) { return p.x() > 0.3 ? 1.0 : 0.0; });  // a step: the limiter acts
  const float outside[3] = {0.f, 293.15f, 0.5f};
  const double dt = 0.08;  // up to ~2.6 cells per step
  for (AdvectionScheme s : kSchemes) {
    Array3f ref[3], scratch;
    for (int f = 0; f < 3; ++f) advectScalar(g, m.u, m.v, m.w, dt, s, q[f], ref[f], scratch, outside[f]);
    int outsideCells = 0;
    for (std::size_t c = 0; c < ref[1].size(); ++c) outsideCells += ref[1].data[c] == outside[1];
    EXPECT_GT(outsideCells, 0);  // the inflow boundary is exercised
    for (int t = 1; t <= 2; ++t) {
      tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(t));
      Array3f out[3], scr[3];
      DeparturePoints dep;
      CellScalarField fields[3];
      for (int f = 0; f < 3; ++f) fields[f] = CellScalarField{&q[f], &out[f], &scr[f], outside[f]};
      advectCellScalars(g, m.u, m.v, m.w, dt, s, fields, dep);
      for (int f = 0; f < 3; ++f)
        EXPECT_EQ(0, std::memcmp(ref[f].ptr(), out[f].ptr(), ref[f].size() * sizeof(float)))
            << "field " << f << ", scheme " << int(s) << ", threads " << t;
    }
  }
}

TEST(Interpolate, MacVelocityIsTrilinearAndClamped) {
  const GridShape g = cube(8, 0.5);
  Mac m(g);
  // u = x (exact on x-faces), sampled anywhere inside is exact; beyond the faces' box it is clamped.
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i <= g.nx; ++i) m.u(i, j, k) = float(g.origin.x() + i * g.dx);
  const Vec3d p = g.origin + Vec3d(1.37, 2.2, 3.9);
  EXPECT_NEAR(sampleMacVelocity(g, m.u, m.v, m.w, p).x(), p.x(), 1e-5);
  const Vec3d outside = g.origin + Vec3d(9.0, 2.0, 2.0);  // beyond x = 4
  EXPECT_NEAR(sampleMacVelocity(g, m.u, m.v, m.w, outside).x(), g.origin.x() + 4.0, 1e-5);
}


// A closed sheet of z-faces at k = 8 across a 16^3 grid, smoke below it, and a flow that runs along it
// and into it (the sheet's own faces at rest, as the projection leaves them): the advection's stencil
// reaches across the sheet, and only the visibility pass keeps the smoke below.
TEST(Advection, NothingIsInterpolatedAcrossAClosedSheet) {
  GridShape g;
  g.nx = g.ny = g.nz = 16;
  g.dx = 1.0 / 16;
  Array3f u, v, w, q, out, scratch;
  u.resize(17, 16, 16, 0.7f);
  v.resize(16, 17, 16, 0.0f);
  w.resize(16, 16, 17, 0.45f);
  for (int j = 0; j < 16; ++j)
    for (int i = 0; i < 16; ++i) w(i, j, 8) = 0.0f;
  q.resize(16, 16, 16, 0.0f);
  for (int k = 0; k < 8; ++k)
    for (int j = 0; j < 16; ++j)
      for (int i = 0; i < 16; ++i) q(i, j, k) = 1.0f;
  FaceWeights closed;
  closed.x.resize(17, 16, 16, 1.0f);
  closed.y.resize(16, 17, 16, 1.0f);
  closed.z.resize(16, 16, 17, 1.0f);
  for (int j = 0; j < 16; ++j)
    for (int i = 0; i < 16; ++i) closed.z(i, j, 8) = 0.0f;
  DeparturePoints dep;
  const double dt = 1.5 / 16;  // 0.45 m/s moves 0.675 cells across
  for (const AdvectionScheme scheme : {AdvectionScheme::SemiLagrangian, AdvectionScheme::MacCormack}) {
    const CellScalarField f{&q, &out, &scratch, 0.0f};
    const std::span<const CellScalarField> fields(&f, 1);
    advectCellScalars(g, u, v, w, dt, scheme, fields, dep);
    float leakedBefore = 0;
    for (int k = 8; k < 16; ++k)
      for (int j = 0; j < 16; ++j)
        for (int i = 0; i < 16; ++i) leakedBefore = std::max(leakedBefore, out(i, j, k));
    std::vector<std::uint32_t> cells;
    std::vector<std::uint8_t> mask, maskScratch;
    // 0.7 m/s over 1.5 / 16 s is 1.05 cells: a backtrace 2 cells long at most, and 2 for the stencils.
    EXPECT_EQ(visibilityReach(u, v, w, dt, g.dx), 4);
    cellsNearClosedFaces(g, closed, 4, cells, mask, maskScratch);
    EXPECT_EQ(cells.size(), std::size_t(16 * 16 * 10));  // k = 3 .. 12: 4 cells each side of cells 7 and 8
    advectCellScalarsVisible(g, u, v, w, dt, closed, cells, fields);
    float leaked = 0, lowest = 1;
    for (int k = 0; k < 16; ++k)
      for (int j = 0; j < 16; ++j)
        for (int i = 1; i < 16; ++i) {  // (x = 0 takes the inflow)
          if (k >= 8) leaked = std::max(leaked, out(i, j, k));
          else if (k >= 1) lowest = std::min(lowest, out(i, j, k));  // (z = 0 takes the inflow too)
        }
    std::printf("%s: smoke above the sheet after one step %.3g without visibility, %.3g with; lowest below %.3g\n",
                scheme == AdvectionScheme::MacCormack ? "MacCormack" : "semi-Lagrangian", leakedBefore, leaked, lowest);
    EXPECT_GT(leakedBefore, 0.1f);
    EXPECT_EQ(leaked, 0.0f);
    EXPECT_EQ(lowest, 1.0f);
  }
}

TEST(Advection, CellsNearClosedFacesAreTheUnionOfTheFacesBoxes) {
  // Against the definition: every closed face marks the box of its two cells grown by `reach`, clipped to
  // the grid. Random faces of all three axes, domain sides included, on an uneven grid.
  GridShape g;
  g.nx = 23; g.ny = 17; g.nz = 12;
  g.dx = 0.1;
  FaceWeights closed;
  closed.x.resize(24, 17, 12, 1.0f);
  closed.y.resize(23, 18, 12, 1.0f);
  closed.z.resize(23, 17, 13, 1.0f);
  std::mt19937 rng(5);
  Array3f* faces[3] = {&closed.x, &closed.y, &closed.z};
  for (int t = 0; t < 40; ++t) {
    Array3f& f = *faces[t % 3];
    f.data[std::uniform_int_distribution<std::size_t>(0, f.size() - 1)(rng)] = 0.0f;
  }
  closed.x(0, 3, 4) = 0.0f;    // on the x- side
  closed.z(5, 6, 12) = 0.0f;   // on the z+ side
  std::vector<std::uint32_t> cells;
  std::vector<std::uint8_t> mask, scratch;
  for (const int reach : {0, 1, 3}) {
    std::vector<std::uint8_t> want(g.cellCount(), 0);
    const int n[3] = {g.nx, g.ny, g.nz};
    for (int axis = 0; axis < 3; ++axis) {
      const Array3f& f = *faces[axis];
      for (int k = 0; k < f.nz; ++k)
        for (int j = 0; j < f.ny; ++j)
          for (int i = 0; i < f.nx; ++i) {
            if (f(i, j, k) != 0.0f) continue;
            int lo[3] = {i - reach, j - reach, k - reach}, hi[3] = {i + reach, j + reach, k + reach};
            lo[axis] -= 1;
            for (int d = 0; d < 3; ++d) { lo[d] = std::max(lo[d], 0); hi[d] = std::min(hi[d], n[d] - 1); }
            for (int c = lo[2]; c <= hi[2]; ++c)
              for (int b = lo[1]; b <= hi[1]; ++b)
                for (int a = lo[0]; a <= hi[0]; ++a) want[std::size_t(a) + std::size_t(g.nx) * (std::size_t(b) + std::size_t(g.ny) * std::size_t(c))] = 1;
          }
    }
    std::vector<std::uint32_t> expected;
    for (std::size_t c = 0; c < want.size(); ++c)
      if (want[c]) expected.push_back(std::uint32_t(c));
    cellsNearClosedFaces(g, closed, reach, cells, mask, scratch);
    EXPECT_EQ(cells, expected) << "reach " << reach;
    EXPECT_GT(cells.size(), 0u);
  }
}

}  // namespace
}  // namespace mb
