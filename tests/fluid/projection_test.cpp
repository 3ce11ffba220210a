// The pressure projection (engine/fluid/projection.h): divergence removed (or set to a source), solid
// faces carrying the solid velocity, hydrostatic rest in a closed box, idempotence, MGPCG vs CHOLMOD.
// Free surface (projectFreeSurface, ghost fluid): a still pool with its surface inside a cell stays still
// over 100 steps of gravity + projection + extrapolation, hydrostatic pressure under a tilted surface, the
// liquid divergence free, reuse of the hierarchy for a moved surface.
#include "engine/fluid/projection.h"
#include "engine/levelset/extrapolate.h"
#include "tests/support/grid_fill.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <stdexcept>
#include <string>

namespace mb {
namespace {

constexpr std::uint8_t kF = std::uint8_t(CellKind::Fluid);
constexpr std::uint8_t kS = std::uint8_t(CellKind::Solid);

struct Scene {
  GridShape g;
  Array3u8 kind;
  DomainBoundary bc;
  Array3f u, v, w, p;
};

/// 36 x 32 x 28 cells, dx = 0.05: a Solid sphere and a Solid box; Walls except XMax and YMax (Open).
Scene obstacleScene(unsigned seed) {
  Scene s;
  s.g.nx = 36; s.g.ny = 32; s.g.nz = 28; s.g.dx = 0.05;
  s.kind.resize(36, 32, 28, kF);
  for (int k = 0; k < 28; ++k)
    for (int j = 0; j < 32; ++j)
      for (int i = 0; i < 36; ++i) {
        const double x = i + 0.5 - 12, y = j + 0.5 - 16, z = k + 0.5 - 14;
        if (x * x + y * y + z * z < 36.0) s.kind(i, j, k) = kS;
        if (i >= 24 && i < 30 && j >= 4 && j < 12 && k >= 10 && k < 20) s.kind(i, j, k) = kS;
      }
  s.bc.fill(BoundaryKind::Wall);
  s.bc[int(Side::XMax)] = BoundaryKind::Open;
  s.bc[int(Side::YMax)] = BoundaryKind::Open;
  std::mt19937 gen(seed);
  std::uniform_real_distribution<float> d(-1.0f, 1.0f);
  s.u.resize(37, 32, 28); s.v.resize(36, 33, 28); s.w.resize(36, 32, 29);
  for (auto* a : {&s.u, &s.v, &s.w}) for (float& x : a->data) x = d(gen);
  return s;
}

/// max over Fluid cells of |div u - source|, computed here independently of the projector.
double maxDivergence(const Scene& s, const Array3f* source = nullptr) {
  double mx = 0;
  for (int k = 0; k < s.g.nz; ++k)
    for (int j = 0; j < s.g.ny; ++j)
      for (int i = 0; i < s.g.nx; ++i) {
        if (s.kind(i, j, k) != kF) continue;
        const double div = (double(s.u(i + 1, j, k)) - s.u(i, j, k) + double(s.v(i, j + 1, k)) - s.v(i, j, k) +
                            double(s.w(i, j, k + 1)) - s.w(i, j, k)) / s.g.dx;
        mx = std::max(mx, std::fabs(div - (source ? (*source)(i, j, k) : 0.0)));
      }
  return mx;
}

TEST(Projection, RemovesDivergenceAndImposesSolidVelocity) {
  Scene s = obstacleScene(1);
  const double before = maxDivergence(s);
  // A solid moving with (0.3, -0.2, 0.1): its faces must carry that normal velocity afterwards.
  Array3f su, sv, sw;
  su.resize(37, 32, 28, 0.3f); sv.resize(36, 33, 28, -0.2f); sw.resize(36, 32, 29, 0.1f);
  PressureProjector proj;
  const ProjectionStats st = proj.project(s.g, s.kind, s.bc, 0.01, 1.0, s.u, s.v, s.w, s.p, nullptr, &su, &sv, &sw);
  EXPECT_TRUE(st.converged);
  EXPECT_LE(st.iterations, 12);
  EXPECT_LT(st.relativeResidual, 1e-6);
  const double after = maxDivergence(s);
  EXPECT_LT(after, 1e-5 * before);
  EXPECT_NEAR(st.maxDivergence, after, 1e-9 * before);
  // Solid faces: next to a Solid cell, or on a Wall side.
  int solidFaces = 0;
  for (int k = 0; k < 28; ++k)
    for (int j = 0; j < 32; ++j)
      for (int i = 0; i <= 36; ++i) {
        const bool wall = i == 0;  // XMin is a Wall, XMax Open
        const bool nearSolid = (i > 0 && s.kind(i - 1, j, k) == kS) || (i < 36 && s.kind(i, j, k) == kS);
        if (wall || nearSolid) { ASSERT_EQ(s.u(i, j, k), 0.3f) << i << "," << j << "," << k; ++solidFaces; }
      }
  for (int k = 0; k < 28; ++k)
    for (int i = 0; i < 36; ++i) ASSERT_EQ(s.v(i, 0, k), -0.2f);  // YMin Wall
  EXPECT_GT(solidFaces, 1000);
  // The pressure is zero off Fluid and finite everywhere.
  for (std::size_t c = 0; c < s.p.size(); ++c) {
    ASSERT_TRUE(std::isfinite(s.p.data[c]));
    if (s.kind.data[c] != kF) ASSERT_EQ(s.p.data[c], 0.0f);
  }
}

TEST(Projection, MeetsDivergenceSource) {
  Scene s = obstacleScene(2);
  Array3f src;
  src.resize(36, 32, 28, 0.0f);
  for (int k = 4; k < 12; ++k)
    for (int j = 20; j < 28; ++j)
      for (int i = 4; i < 14; ++i) src(i, j, k) = 15.0f;  // expansion of a burning region, 1/s
  const double before = maxDivergence(s, &src);
  PressureProjector proj;
  const ProjectionStats st = proj.project(s.g, s.kind, s.bc, 0.01, 1.2, s.u, s.v, s.w, s.p, &src);
  EXPECT_TRUE(st.converged);
  EXPECT_LT(maxDivergence(s, &src), 1e-5 * before);
  EXPECT_LT(st.maxDivergence, 1e-5 * before);
}

TEST(Projection, StratifiedFluidInClosedBoxStaysAtRest) {
  // u* = dt g on the v faces (gravity, nothing else) in a closed box with a Solid block: the projection
  // must remove it exactly and leave the hydrostatic pressure p(j+1) - p(j) = rho g dx.
  Scene s;
  s.g.nx = 24; s.g.ny = 32; s.g.nz = 20; s.g.dx = 0.1;
  s.kind.resize(24, 32, 20, kF);
  for (int k = 6; k < 12; ++k)
    for (int j = 8; j < 14; ++j)
      for (int i = 5; i < 15; ++i) s.kind(i, j, k) = kS;
  s.bc.fill(BoundaryKind::Wall);
  const double dt = 0.02, g = -9.81, rho = 1000.0;
  s.u.resize(25, 32, 20, 0.0f); s.w.resize(24, 32, 21, 0.0f);
  s.v.resize(24, 33, 20, float(dt * g));
  PressureProjector proj;
  ProjectionOptions o;
  o.tolerance = 1e-10;
  proj.setOptions(o);
  const ProjectionStats st = proj.project(s.g, s.kind, s.bc, dt, rho, s.u, s.v, s.w, s.p);
  EXPECT_TRUE(st.converged);
  double vmax = 0;
  for (auto* a : {&s.u, &s.v, &s.w}) for (float x : a->data) vmax = std::max(vmax, std::fabs(double(x)));
  EXPECT_LT(vmax, 1e-6 * dt * std::fabs(g));
  for (int k = 0; k < 20; ++k)
    for (int j = 0; j + 1 < 32; ++j)
      for (int i = 0; i < 24; ++i)
        if (s.kind(i, j, k) == kF && s.kind(i, j + 1, k) == kF)
          ASSERT_NEAR(s.p(i, j + 1, k) - s.p(i, j, k), rho * g * s.g.dx, 1e-3 * rho * std::fabs(g) * s.g.dx);
}

TEST(Projection, SecondProjectionChangesNothing) {
  Scene s = obstacleScene(3);
  PressureProjector proj;
  proj.project(s.g, s.kind, s.bc, 0.01, 1.0, s.u, s.v, s.w, s.p);
  const Array3f u1 = s.u, v1 = s.v, w1 = s.w;
  const ProjectionStats st = proj.project(s.g, s.kind, s.bc, 0.01, 1.0, s.u, s.v, s.w, s.p);
  EXPECT_FALSE(st.setupDone);  // same pattern: the hierarchy is reused
  double change = 0, mag = 0;
  for (std::size_t c = 0; c < u1.size(); ++c) { change = std::max(change, double(std::fabs(s.u.data[c] - u1.data[c]))); mag = std::max(mag, double(std::fabs(u1.data[c]))); }
  for (std::size_t c = 0; c < v1.size(); ++c) change = std::max(change, double(std::fabs(s.v.data[c] - v1.data[c])));
  for (std::size_t c = 0; c < w1.size(); ++c) change = std::max(change, double(std::fabs(s.w.data[c] - w1.data[c])));
  EXPECT_LT(change, 1e-5 * mag);
}

TEST(Projection, CholmodAndMgpcgAgree) {
  Scene a = obstacleScene(4), b = obstacleScene(4);
  PressureProjector pm, pc;
  ProjectionOptions o;
  o.method = ProjectionOptions::Method::Cholmod;
  pc.setOptions(o);
  const ProjectionStats sm = pm.project(a.g, a.kind, a.bc, 0.01, 1.0, a.u, a.v, a.w, a.p);
  const ProjectionStats sc = pc.project(b.g, b.kind, b.bc, 0.01, 1.0, b.u, b.v, b.w, b.p);
  EXPECT_LT(sc.relativeResidual, 1e-10);
  EXPECT_GT(sm.iterations, 0);
  double dp = 0, pmax = 0;
  for (std::size_t c = 0; c < a.p.size(); ++c) { dp = std::max(dp, double(std::fabs(a.p.data[c] - b.p.data[c]))); pmax = std::max(pmax, double(std::fabs(b.p.data[c]))); }
  EXPECT_LT(dp, 1e-4 * pmax);
  EXPECT_LT(maxDivergence(b), 1e-5 * pmax);
}

TEST(Projection, NonFiniteInputIsReported) {
  Scene s = obstacleScene(5);
  s.u(3, 4, 5) = std::nanf("");
  PressureProjector proj;
  try {
    proj.project(s.g, s.kind, s.bc, 0.01, 1.0, s.u, s.v, s.w, s.p);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("pressure solve"), std::string::npos) << msg;
    EXPECT_NE(msg.find("iteration"), std::string::npos) << msg;
  }
}

TEST(Projection, RebuildsOnlyForNewPatterns) {
  Scene s = obstacleScene(6);
  PressureProjector proj;
  EXPECT_TRUE(proj.project(s.g, s.kind, s.bc, 0.01, 1.0, s.u, s.v, s.w, s.p).setupDone);
  EXPECT_FALSE(proj.project(s.g, s.kind, s.bc, 0.01, 1.0, s.u, s.v, s.w, s.p).setupDone);
  s.kind(1, 1, 1) = kS;
  EXPECT_TRUE(proj.project(s.g, s.kind, s.bc, 0.01, 1.0, s.u, s.v, s.w, s.p).setupDone);
  s.bc[int(Side::ZMax)] = BoundaryKind::Open;
  EXPECT_TRUE(proj.project(s.g, s.kind, s.bc, 0.01, 1.0, s.u, s.v, s.w, s.p).setupDone);
}

// ---- Free surface ----

constexpr std::uint8_t kA = std::uint8_t(CellKind::Air);

struct Liquid {
  GridShape g;
  Array3f phi;
  Array3u8 solid;  // Solid marks (everything else is ignored by projectFreeSurface)
  DomainBoundary bc;
  Array3f u, v, w, p;
};

/// max over liquid cells (phi < 0, not Solid) of |div u| (1/s), computed here from the faces.
double maxLiquidDivergence(const Liquid& L) {
  double mx = 0;
  for (int k = 0; k < L.g.nz; ++k)
    for (int j = 0; j < L.g.ny; ++j)
      for (int i = 0; i < L.g.nx; ++i) {
        if (!(L.phi(i, j, k) < 0) || L.solid(i, j, k) == kS) continue;
        const double div = (double(L.u(i + 1, j, k)) - L.u(i, j, k) + double(L.v(i, j + 1, k)) - L.v(i, j, k) +
                            double(L.w(i, j, k + 1)) - L.w(i, j, k)) / L.g.dx;
        mx = std::max(mx, std::fabs(div));
      }
  return mx;
}

/// A dam break in a closed 32 x 28 x 24 tank (dx = 0.05), a Solid post through the liquid, random velocities.
Liquid damBreak(unsigned seed) {
  Liquid L;
  L.g.nx = 32; L.g.ny = 28; L.g.nz = 24; L.g.dx = 0.05;
  L.g.origin = Vec3d(-0.2, 0.1, 0.3);
  test::fill(L.g, L.phi, [&](const Vec3d& q) {
    const Vec3d d = q - L.g.origin - Vec3d(0.6137, 0.8291, 0.5773);  // the block's far corner
    const Vec3d o(std::max(d.x(), 0.0), std::max(d.y(), 0.0), std::max(d.z(), 0.0));
    return o.norm() + std::min(d.maxCoeff(), 0.0);
  });
  L.solid.resize(32, 28, 24, kF);
  for (int k = 8; k < 12; ++k)
    for (int j = 0; j < 28; ++j)
      for (int i = 4; i < 7; ++i) L.solid(i, j, k) = kS;
  L.bc.fill(BoundaryKind::Wall);
  std::mt19937 gen(seed);
  std::uniform_real_distribution<float> d(-1.0f, 1.0f);
  L.u.resize(33, 28, 24); L.v.resize(32, 29, 24); L.w.resize(32, 28, 25);
  for (auto* a : {&L.u, &L.v, &L.w}) for (float& x : a->data) x = d(gen);
  return L;
}

TEST(ProjectionFreeSurface, CellKindsFollowPhiAndSolidMarks) {
  Liquid L = damBreak(1);
  Array3u8 kind;
  liquidCellKinds(L.phi, &L.solid, kind);
  for (std::size_t c = 0; c < kind.size(); ++c) {
    const std::uint8_t expect = L.solid.data[c] == kS ? kS : (L.phi.data[c] < 0 ? kF : kA);
    ASSERT_EQ(kind.data[c], expect);
  }
}

TEST(ProjectionFreeSurface, LiquidIsDivergenceFreeAndAgreesWithCholmod) {
  Liquid a = damBreak(2), b = damBreak(2);
  const double before = maxLiquidDivergence(a);
  PressureProjector pm, pc;
  ProjectionOptions o;
  o.method = ProjectionOptions::Method::Cholmod;
  pc.setOptions(o);
  const ProjectionStats sm = pm.projectFreeSurface(a.g, a.phi, a.solid, a.bc, 0.01, 1000.0, a.u, a.v, a.w, a.p);
  const ProjectionStats sc = pc.projectFreeSurface(b.g, b.phi, b.solid, b.bc, 0.01, 1000.0, b.u, b.v, b.w, b.p);
  EXPECT_TRUE(sm.converged);
  EXPECT_LE(sm.iterations, 15);
  EXPECT_LT(sc.relativeResidual, 1e-10);
  // The ghost-fluid face gradient is the operator's: the liquid ends divergence free to the tolerance.
  const double after = maxLiquidDivergence(a);
  std::printf("[projection] dam break, free surface: %d iterations, max |div| %.2e -> %.2e (CHOLMOD %.2e)\n",
              sm.iterations, before, after, maxLiquidDivergence(b));
  EXPECT_LT(after, 1e-5 * before);
  EXPECT_NEAR(sm.maxDivergence, after, 1e-9 * before);
  EXPECT_LT(maxLiquidDivergence(b), 1e-6 * before);
  double dp = 0, pmax = 0;
  for (std::size_t c = 0; c < a.p.size(); ++c) {
    dp = std::max(dp, double(std::fabs(a.p.data[c] - b.p.data[c])));
    pmax = std::max(pmax, double(std::fabs(b.p.data[c])));
    if (pm.liquidKinds().data[c] != kF) ASSERT_EQ(a.p.data[c], 0.0f);
  }
  EXPECT_LT(dp, 1e-4 * pmax);
  // Solid faces still take the solid velocity (0 here).
  for (int k = 8; k < 12; ++k)
    for (int j = 0; j < 28; ++j) ASSERT_EQ(a.u(5, j, k), 0.0f);
}

// The divergence-free extension into the air band: after the liquid's projection and the constant
// extension, every Air cell within the band ends divergence free (to the solver's tolerance) while the
// faces of liquid and Solid cells and the Wall sides keep their values bit for bit, and the faces beyond
// the band are not touched.
TEST(ProjectionFreeSurface, AirBandBecomesDivergenceFreeHoldingTheLiquidsFaces) {
  Liquid L = damBreak(3);
  PressureProjector pm;
  pm.projectFreeSurface(L.g, L.phi, L.solid, L.bc, 0.01, 1000.0, L.u, L.v, L.w, L.p);
  MacExtrapolationWorkspace ext;
  const int band = 5;
  pm.extendLiquidVelocity(L.g, L.phi, band, L.u, L.v, L.w, ext);
  const Array3f u0 = L.u, v0 = L.v, w0 = L.w;
  const float bandDist = float(band * L.g.dx);
  auto bandCell = [&](int i, int j, int k) { return L.solid(i, j, k) != kS && L.phi(i, j, k) >= 0 && L.phi(i, j, k) <= bandDist; };
  auto divergence = [&](int i, int j, int k) {
    return (double(L.u(i + 1, j, k)) - L.u(i, j, k) + double(L.v(i, j + 1, k)) - L.v(i, j, k) +
            double(L.w(i, j, k + 1)) - L.w(i, j, k)) / L.g.dx;
  };
  double before = 0;
  for (int k = 0; k < L.g.nz; ++k)
    for (int j = 0; j < L.g.ny; ++j)
      for (int i = 0; i < L.g.nx; ++i)
        if (bandCell(i, j, k)) before = std::max(before, std::fabs(divergence(i, j, k)));
  AirBandWorkspace ws;
  const ProjectionStats st = makeAirBandDivergenceFree(L.g, L.phi, L.solid, L.bc, band, pm.options(), L.u, L.v, L.w, ws);
  double after = 0;
  for (int k = 0; k < L.g.nz; ++k)
    for (int j = 0; j < L.g.ny; ++j)
      for (int i = 0; i < L.g.nx; ++i)
        if (bandCell(i, j, k)) after = std::max(after, std::fabs(divergence(i, j, k)));
  std::printf("[projection] air band of the dam break: max |div| %.3g -> %.3g 1/s (%d iterations)\n", before, after,
              st.iterations);
  EXPECT_GT(before, 1.0);  // the constant extension is far from divergence free here
  EXPECT_LT(after, 1e-5 * before);
  EXPECT_LT(maxLiquidDivergence(L), 1e-5 * before);  // the liquid's faces are held, so it stays divergence free
  // A face is held if a liquid or Solid cell is on either side or it lies on a (Wall) side; it changes only
  // if a band cell is on one of its sides.
  int heldChanged = 0;
  auto checkAxis = [&](const Array3f& now, const Array3f& was, int ax) {
    const int n[3] = {L.g.nx, L.g.ny, L.g.nz};
    int changed = 0;
    for (int k = 0; k < now.nz; ++k)
      for (int j = 0; j < now.ny; ++j)
        for (int i = 0; i < now.nx; ++i) {
          const int c[3] = {i, j, k};
          const int a = c[ax];
          int lo[3] = {i, j, k};
          lo[ax] = a - 1;
          bool held = a == 0 || a == n[ax], anyBand = false;
          const int* cells[2] = {lo, c};
          for (const int* cell : cells) {
            if (cell[ax] < 0 || cell[ax] >= n[ax]) continue;
            const int x = cell[0], y = cell[1], z = cell[2];
            if (L.solid(x, y, z) == kS || L.phi(x, y, z) < 0) held = true;
            if (bandCell(x, y, z)) anyBand = true;
          }
          if (held || !anyBand) {
            if (now(i, j, k) != was(i, j, k)) ++heldChanged;
          } else if (now(i, j, k) != was(i, j, k)) {
            ++changed;
          }
        }
    return changed;
  };
  const int changed = checkAxis(L.u, u0, 0) + checkAxis(L.v, v0, 1) + checkAxis(L.w, w0, 2);
  EXPECT_EQ(heldChanged, 0) << "faces of liquid or Solid cells, Wall sides or beyond the band changed";
  EXPECT_GT(changed, 0);
}

TEST(ProjectionFreeSurface, MovedSurfaceReusesTheHierarchy) {
  // Same Fluid/Air pattern, the surface shifted inside its cells: no new setup, and the same result as a
  // projector that starts from that phi.
  Liquid a = damBreak(3);
  PressureProjector reused, fresh;
  Array3f u = a.u, v = a.v, w = a.w;
  EXPECT_TRUE(reused.projectFreeSurface(a.g, a.phi, a.solid, a.bc, 0.01, 1000.0, u, v, w, a.p).setupDone);
  Array3f phi1 = a.phi;
  for (float& x : phi1.data) x += (x < 0 ? -1.0f : 1.0f) * 0.004f;  // no cell changes sign
  Array3f u1 = a.u, v1 = a.v, w1 = a.w, p1, u2 = a.u, v2 = a.v, w2 = a.w, p2;
  EXPECT_FALSE(reused.projectFreeSurface(a.g, phi1, a.solid, a.bc, 0.01, 1000.0, u1, v1, w1, p1).setupDone);
  fresh.projectFreeSurface(a.g, phi1, a.solid, a.bc, 0.01, 1000.0, u2, v2, w2, p2);
  EXPECT_EQ(u1.data, u2.data);
  EXPECT_EQ(v1.data, v2.data);
  EXPECT_EQ(w1.data, w2.data);
  EXPECT_EQ(p1.data, p2.data);
  // The smoke path on the same projector afterwards rebuilds (no ghost diagonal left behind).
  Array3u8 kinds = reused.liquidKinds();
  EXPECT_TRUE(reused.project(a.g, kinds, a.bc, 0.01, 1000.0, u1, v1, w1, p1).setupDone);
}

TEST(ProjectionFreeSurface, BitIdenticalAtOneAndTwoThreads) {
  // Projection and extrapolation of the dam break: the same bits at any thread count (state hash contract).
  auto run = [](int threads) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
    Liquid L = damBreak(4);
    PressureProjector proj;
    const ProjectionStats st = proj.projectFreeSurface(L.g, L.phi, L.solid, L.bc, 0.01, 1000.0, L.u, L.v, L.w, L.p);
    MacExtrapolationWorkspace ws;
    extrapolateMacVelocity(L.g, L.phi, 3, L.u, L.v, L.w, ws);
    return std::make_pair(st.iterations, L);
  };
  const auto [i1, a] = run(1);
  const auto [i2, b] = run(2);
  EXPECT_EQ(i1, i2);
  EXPECT_EQ(a.u.data, b.u.data);
  EXPECT_EQ(a.v.data, b.v.data);
  EXPECT_EQ(a.w.data, b.w.data);
  EXPECT_EQ(a.p.data, b.p.data);
}

/// A still pool: surface at height h (world), Walls all round; n^3-ish tank.
Liquid stillPool(double h) {
  Liquid L;
  L.g.nx = 20; L.g.ny = 32; L.g.nz = 16; L.g.dx = 0.05;
  test::fill(L.g, L.phi, [&](const Vec3d& q) { return q.y() - h; });
  L.solid.resize(20, 32, 16, kF);
  L.bc.fill(BoundaryKind::Wall);
  L.u.resize(21, 32, 16, 0.0f); L.v.resize(20, 33, 16, 0.0f); L.w.resize(20, 32, 17, 0.0f);
  return L;
}

TEST(ProjectionFreeSurface, StillPoolStaysStillOver100Steps) {
  // Gravity added to every v face, projected, extrapolated into the air, 100 times. With the ghost fluid the
  // hydrostatic pressure p = rho g (h - y) is an exact discrete solution for a surface anywhere in a cell,
  // so the velocity stays at the solver's rounding. With theta = 1 (ghostFluid off) the flat pool also stays
  // still, but its pressure is that of a surface at the next Air cell centre: off by rho g (y_air - h).
  const double g = 9.81, rho = 1000.0, dt = 0.01, h = 0.7137;  // h = 14.274 cells
  for (const bool ghost : {true, false}) {
    Liquid L = stillPool(h);
    PressureProjector proj;
    ProjectionOptions o;
    o.ghostFluid = ghost;
    proj.setOptions(o);
    MacExtrapolationWorkspace ws;
    double vmax = 0;
    int maxIt = 0;
    for (int step = 0; step < 100; ++step) {
      for (float& x : L.v.data) x = float(x - g * dt);
      const ProjectionStats st = proj.projectFreeSurface(L.g, L.phi, L.solid, L.bc, dt, rho, L.u, L.v, L.w, L.p);
      ASSERT_TRUE(st.converged);
      maxIt = std::max(maxIt, st.iterations);
      extrapolateMacVelocity(L.g, L.phi, 3, L.u, L.v, L.w, ws);
    }
    // Velocity in the liquid and the extrapolated band (faces whose cells lie within 2 dx of the surface).
    const int top = int((h + 2 * L.g.dx) / L.g.dx);
    for (int k = 0; k < 16; ++k)
      for (int j = 0; j < top; ++j)
        for (int i = 0; i < 20; ++i) {
          vmax = std::max({vmax, double(std::fabs(L.u(i, j, k))), double(std::fabs(L.v(i, j, k))),
                           double(std::fabs(L.w(i, j, k)))});
        }
    // Pressure against hydrostatics: the surface at h (ghost) or at the first Air cell centre (theta = 1).
    const double yAir = (std::floor(h / L.g.dx - 0.5) + 1.5) * L.g.dx;  // centre of the first Air cell
    const double surface = ghost ? h : yAir;
    double perr = 0;
    for (int j = 0; j < 32; ++j) {
      const double y = (j + 0.5) * L.g.dx;
      if (y >= h) continue;
      for (int k = 0; k < 16; ++k)
        for (int i = 0; i < 20; ++i) perr = std::max(perr, std::fabs(L.p(i, j, k) - rho * g * (surface - y)));
    }
    std::printf("[projection] still pool, %s: max |u| %.2e m/s after 100 steps (%d it. max), pressure vs "
                "rho g (%s - y): %.2e Pa (rho g dx = %.0f Pa)\n",
                ghost ? "ghost fluid" : "theta = 1", vmax, maxIt, ghost ? "h" : "y_air", perr, rho * g * L.g.dx);
    EXPECT_LT(vmax, 1e-3 * std::sqrt(g * h));
    EXPECT_LT(perr, 1e-3 * rho * g * L.g.dx);
  }
}

TEST(ProjectionFreeSurface, HydrostaticPressureUnderTiltedSurface) {
  // One-cell-wide liquid columns between Solid walls under a tilted plane y = 0.5 + 0.35 (x - 0.4): in each
  // column the liquid is a hydrostatic column whose surface is the plane's height at the column's centre
  // (the ghost fluid finds it between the two cell centres it falls between). From rest, gravity projected:
  // p at depth d must be rho g d. With theta = 1 the surface snaps to the next cell centre above it and the
  // pressure at depth d is off by up to rho g dx (100% at d = dx).
  const double g = 9.81, rho = 1000.0, dt = 0.01;
  const Vec3d n = Vec3d(-0.35, 1.0, 0.0).normalized();
  auto height = [](double x) { return 0.5 + 0.35 * (x - 0.4); };
  for (const bool ghost : {true, false}) {
    Liquid L;
    L.g.nx = 31; L.g.ny = 40; L.g.nz = 4; L.g.dx = 0.025;
    test::fill(L.g, L.phi, [&](const Vec3d& q) { return n.dot(q - Vec3d(0.4, 0.5, 0.0)); });
    L.solid.resize(31, 40, 4, kF);
    for (int k = 0; k < 4; ++k)
      for (int j = 0; j < 40; ++j)
        for (int i = 1; i < 31; i += 2) L.solid(i, j, k) = kS;
    L.bc.fill(BoundaryKind::Wall);
    L.u.resize(32, 40, 4, 0.0f); L.w.resize(31, 40, 5, 0.0f);
    L.v.resize(31, 41, 4, float(-g * dt));
    PressureProjector proj;
    ProjectionOptions o;
    o.ghostFluid = ghost;
    // Direct solve: this checks the discretization. (The one-cell Solid walls between the columns vanish on
    // MGPCG's coarse levels, which then couple the columns: MGPCG needs ~100 iterations for 1e-9 here.)
    o.method = ProjectionOptions::Method::Cholmod;
    proj.setOptions(o);
    const ProjectionStats st = proj.projectFreeSurface(L.g, L.phi, L.solid, L.bc, dt, rho, L.u, L.v, L.w, L.p);
    ASSERT_TRUE(st.converged);
    double worstRel = 0, worstDeep = 0, vmax = 0;
    for (int i = 0; i < 31; i += 2) {
      const double hc = height((i + 0.5) * L.g.dx);
      for (int k = 0; k < 4; ++k)
        for (int j = 0; j < 40; ++j) {
          const double y = (j + 0.5) * L.g.dx, d = hc - y;
          if (d <= 0) continue;
          const double rel = std::fabs(L.p(i, j, k) - rho * g * d) / (rho * g * d);
          worstRel = std::max(worstRel, rel);
          if (d > 4 * L.g.dx) worstDeep = std::max(worstDeep, rel);
          vmax = std::max(vmax, double(std::fabs(L.v(i, j, k))));
        }
    }
    std::printf("[projection] tilted surface columns, %s: p vs rho g d worst %.2e (deeper than 4 dx: %.2e), "
                "max |v| %.1e\n", ghost ? "ghost fluid" : "theta = 1", worstRel, worstDeep, vmax);
    if (ghost) {
      EXPECT_LT(worstRel, 1e-4);   // far inside "a few %": measured 2e-7, the solver's rounding
      EXPECT_LT(vmax, 1e-6);       // each column is in exact discrete equilibrium
    } else {
      EXPECT_GT(worstRel, 0.2);    // the snapped surface: large relative error just below it
      EXPECT_LT(worstDeep, 0.26);  // at most dx / d = 1/4 deeper than 4 dx
    }
  }
}

// ---- Face weights (variable density of solid-fluid coupling, closed shell faces) ----

FaceWeights constantWeights(int nx, int ny, int nz, float value) {
  FaceWeights fw;
  fw.x.resize(nx + 1, ny, nz, value);
  fw.y.resize(nx, ny + 1, nz, value);
  fw.z.resize(nx, ny, nz + 1, value);
  return fw;
}

/// The coupling solve's scene: an n^3 box of fluid (all cells unknowns), Walls, Open top, a sphere of radius
/// 0.2 n (face centres inside it) of density rhoSolid in a fluid of density rhoFluid: w_f = rhoFluid / rho_f.
Scene couplingScene(int n, double rhoSolid, double rhoFluid, unsigned seed, FaceWeights& fw) {
  Scene s;
  s.g.nx = s.g.ny = s.g.nz = n;
  s.g.dx = 1.0 / n;
  s.kind.resize(n, n, n, kF);
  s.bc.fill(BoundaryKind::Wall);
  s.bc[int(Side::YMax)] = BoundaryKind::Open;
  fw = constantWeights(n, n, n, 1.0f);
  const double r = 0.2 * n;
  const float in = float(rhoFluid / rhoSolid);
  auto mark = [&](Array3f& a, double ox, double oy, double oz) {
    for (int k = 0; k < a.nz; ++k)
      for (int j = 0; j < a.ny; ++j)
        for (int i = 0; i < a.nx; ++i) {
          const double x = i + ox - n / 2.0, y = j + oy - n / 2.0, z = k + oz - n / 2.0;
          if (x * x + y * y + z * z < r * r) a(i, j, k) = in;
        }
  };
  mark(fw.x, 0.0, 0.5, 0.5);
  mark(fw.y, 0.5, 0.0, 0.5);
  mark(fw.z, 0.5, 0.5, 0.0);
  std::mt19937 gen(seed);
  std::uniform_real_distribution<float> d(-1.0f, 1.0f);
  s.u.resize(n + 1, n, n); s.v.resize(n, n + 1, n); s.w.resize(n, n, n + 1);
  for (auto* a : {&s.u, &s.v, &s.w}) for (float& x : a->data) x = d(gen);
  return s;
}

TEST(ProjectionWeighted, DensityJumpOf1000EndsDivergenceFree) {
  // Both directions of a 1:1000 jump: a light sphere (density 1) in water (1000), and a heavy sphere (1000)
  // in air (1). The update u_f -= dt/rho w_f (p_n - p_c)/dx uses the operator's weights: divergence free to
  // the solver tolerance, and each face's change is exactly the weighted pressure difference.
  struct Case { double rhoSolid, rhoFluid; };
  for (const Case c : {Case{1.0, 1000.0}, Case{1000.0, 1.0}}) {
    FaceWeights fw;
    Scene s = couplingScene(32, c.rhoSolid, c.rhoFluid, 7, fw);
    const Scene before = s;
    const double div0 = maxDivergence(s);
    PressureProjector proj;
    ProjectionOptions o;
    o.tolerance = 1e-8;
    proj.setOptions(o);
    const double dt = 0.01;
    const ProjectionStats st = proj.project(s.g, s.kind, s.bc, dt, c.rhoFluid, s.u, s.v, s.w, s.p, nullptr, nullptr,
                                            nullptr, nullptr, &fw);
    const double div1 = maxDivergence(s);
    std::printf("[projection] sphere %.0f in %.0f, 32^3: %d iterations, max |div| %.2e -> %.2e\n", c.rhoSolid,
                c.rhoFluid, st.iterations, div0, div1);
    EXPECT_TRUE(st.converged);
    EXPECT_LT(div1, 1e-6 * div0);
    EXPECT_NEAR(st.maxDivergence, div1, 1e-9 * div0);
    // Interior x-faces: u - u* = -dt/rho w_f (p_i - p_{i-1}) / dx (p is float: compare to its rounding).
    double maxErr = 0.0, maxChange = 0.0;
    for (int k = 0; k < 32; ++k)
      for (int j = 0; j < 32; ++j)
        for (int i = 1; i < 32; ++i) {
          const double change = double(s.u(i, j, k)) - double(before.u(i, j, k));
          const double expect = -dt / c.rhoFluid * double(fw.x(i, j, k)) * (double(s.p(i, j, k)) - double(s.p(i - 1, j, k))) / s.g.dx;
          maxErr = std::max(maxErr, std::fabs(change - expect));
          maxChange = std::max(maxChange, std::fabs(change));
        }
    EXPECT_GT(maxChange, 0.1);
    EXPECT_LT(maxErr, 1e-5 * maxChange);
  }
}

TEST(ProjectionWeighted, CholmodAndMgpcgAgreeWithWeights) {
  FaceWeights fw;
  Scene a = couplingScene(20, 1000.0, 1.0, 8, fw);
  Scene b = a;
  PressureProjector pm, pc;
  ProjectionOptions o;
  o.tolerance = 1e-9;
  pm.setOptions(o);
  o.method = ProjectionOptions::Method::Cholmod;
  pc.setOptions(o);
  pm.project(a.g, a.kind, a.bc, 0.01, 1.0, a.u, a.v, a.w, a.p, nullptr, nullptr, nullptr, nullptr, &fw);
  const ProjectionStats sc = pc.project(b.g, b.kind, b.bc, 0.01, 1.0, b.u, b.v, b.w, b.p, nullptr, nullptr, nullptr, nullptr, &fw);
  EXPECT_LT(sc.relativeResidual, 1e-10);
  double dp = 0, pmax = 0, du = 0, umax = 0;
  for (std::size_t c = 0; c < a.p.size(); ++c) { dp = std::max(dp, double(std::fabs(a.p.data[c] - b.p.data[c]))); pmax = std::max(pmax, double(std::fabs(b.p.data[c]))); }
  for (std::size_t c = 0; c < a.u.size(); ++c) { du = std::max(du, double(std::fabs(a.u.data[c] - b.u.data[c]))); umax = std::max(umax, double(std::fabs(b.u.data[c]))); }
  EXPECT_LT(dp, 1e-5 * pmax);
  EXPECT_LT(du, 1e-5 * umax);
}

TEST(ProjectionWeighted, ClosedSheetTakesTheSolidVelocityAndIsolatesTheOtherSide) {
  // A closed box cut by a plane of zero-weight x-faces at i = 8 (a shell across the box): two enclosed
  // components, the sheet's faces solid.
  const int n = 16, cut = 8;
  Scene s;
  s.g.nx = s.g.ny = s.g.nz = n;
  s.g.dx = 0.1;
  s.kind.resize(n, n, n, kF);
  s.bc.fill(BoundaryKind::Wall);
  FaceWeights fw = constantWeights(n, n, n, 1.0f);
  Array3f su;
  su.resize(n + 1, n, n, 0.0f);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j) { fw.x(cut, j, k) = 0.0f; su(cut, j, k) = 0.25f; }
  // 1. Random u*: the sheet's faces take the given solid velocity, the walls theirs (0).
  std::mt19937 gen(9);
  std::uniform_real_distribution<float> d(-1.0f, 1.0f);
  s.u.resize(n + 1, n, n); s.v.resize(n, n + 1, n); s.w.resize(n, n, n + 1);
  for (auto* a : {&s.u, &s.v, &s.w}) for (float& x : a->data) x = d(gen);
  PressureProjector proj;
  ProjectionOptions o;
  o.tolerance = 1e-10;
  proj.setOptions(o);
  proj.project(s.g, s.kind, s.bc, 0.01, 1.0, s.u, s.v, s.w, s.p, nullptr, &su, nullptr, nullptr, &fw);
  EXPECT_EQ(proj.solver().system().enclosedComponentCount(), 2);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j) {
      ASSERT_EQ(s.u(cut, j, k), 0.25f) << j << "," << k;
      ASSERT_EQ(s.u(0, j, k), 0.0f);
      ASSERT_EQ(s.u(n, j, k), 0.0f);
    }
  // 2. At rest, a compatible source on the left only (+S and -S halves), the sheet at rest: the right side
  //    keeps p = 0 and u = 0, the left meets its source.
  for (auto* a : {&s.u, &s.v, &s.w}) std::fill(a->data.begin(), a->data.end(), 0.0f);
  std::fill(su.data.begin(), su.data.end(), 0.0f);
  Array3f src;
  src.resize(n, n, n, 0.0f);
  for (int k = 2; k < 6; ++k)
    for (int j = 2; j < 14; ++j)
      for (int i = 1; i < 7; ++i) src(i, j, k) = (j < 8 ? 10.0f : -10.0f);
  const ProjectionStats st = proj.project(s.g, s.kind, s.bc, 0.01, 1.0, s.u, s.v, s.w, s.p, &src, &su, nullptr, nullptr, &fw);
  EXPECT_FALSE(st.setupDone);  // same kinds and weights
  double pl = 0, pr = 0, ur = 0, ul = 0;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) (i < cut ? pl : pr) = std::max(i < cut ? pl : pr, double(std::fabs(s.p(i, j, k))));
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i <= n; ++i) (i <= cut ? ul : ur) = std::max(i <= cut ? ul : ur, double(std::fabs(s.u(i, j, k))));
  for (int k = 0; k < n; ++k)
    for (int j = 0; j <= n; ++j)
      for (int i = cut; i < n; ++i) ur = std::max(ur, double(std::fabs(s.v(i, j, k))));
  std::printf("[projection] closed sheet: max |p| left %.3e right %.3e, max |u| left %.3e right %.3e\n", pl, pr, ul, ur);
  EXPECT_GT(pl, 0.0);
  EXPECT_LT(pr, 1e-8 * pl);
  EXPECT_LT(ur, 1e-8 * ul);
  EXPECT_LT(maxDivergence(s, &src), 1e-6 * 10.0);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j) ASSERT_EQ(s.u(cut, j, k), 0.0f);
}

TEST(ProjectionWeighted, RebuildsWhenTheWeightsChange) {
  Scene s = obstacleScene(10);
  FaceWeights fw = constantWeights(36, 32, 28, 1.0f);
  PressureProjector proj;
  auto run = [&](const FaceWeights* w) {
    return proj.project(s.g, s.kind, s.bc, 0.01, 1.0, s.u, s.v, s.w, s.p, nullptr, nullptr, nullptr, nullptr, w).setupDone;
  };
  EXPECT_TRUE(run(&fw));
  EXPECT_FALSE(run(&fw));
  fw.y(3, 4, 5) = 0.5f;  // a shell moved by one face
  EXPECT_TRUE(run(&fw));
  EXPECT_FALSE(run(&fw));
  EXPECT_TRUE(run(nullptr));  // back to the unit operator
  fw.z(1, 2, 3) = -1.0f;
  EXPECT_THROW(run(&fw), std::invalid_argument);
}

TEST(ProjectionWeighted, UnitWeightsAreBitIdenticalToTheUnitProjection) {
  // 36 x 32 x 28 coarsens through even sizes only (to 9 x 8 x 7): unit weights give the unit hierarchy.
  Scene a = obstacleScene(11), b = obstacleScene(11);
  const FaceWeights fw = constantWeights(36, 32, 28, 1.0f);
  PressureProjector pa, pb;
  const ProjectionStats sa = pa.project(a.g, a.kind, a.bc, 0.01, 1.0, a.u, a.v, a.w, a.p);
  const ProjectionStats sb = pb.project(b.g, b.kind, b.bc, 0.01, 1.0, b.u, b.v, b.w, b.p, nullptr, nullptr, nullptr, nullptr, &fw);
  EXPECT_EQ(sa.iterations, sb.iterations);
  EXPECT_EQ(a.u.data, b.u.data);
  EXPECT_EQ(a.v.data, b.v.data);
  EXPECT_EQ(a.w.data, b.w.data);
  EXPECT_EQ(a.p.data, b.p.data);
}

TEST(ProjectionWeighted, BitIdenticalAtOneAndTwoThreads) {
  auto run = [](int threads) {
    tbb::task_arena arena(threads);
    Scene s;
    arena.execute([&] {
      FaceWeights fw;
      s = couplingScene(40, 1.0, 1000.0, 12, fw);
      PressureProjector proj;
      proj.project(s.g, s.kind, s.bc, 0.01, 1000.0, s.u, s.v, s.w, s.p, nullptr, nullptr, nullptr, nullptr, &fw);
    });
    return s;
  };
  const Scene a = run(1), b = run(2);
  EXPECT_EQ(a.u.data, b.u.data);
  EXPECT_EQ(a.v.data, b.v.data);
  EXPECT_EQ(a.w.data, b.w.data);
  EXPECT_EQ(a.p.data, b.p.data);
}

TEST(ProjectionWeighted, FreeSurfaceWithWeightsIsDivergenceFreeAndAgreesWithCholmod) {
  // The dam break with weights in [0.5, 2] on every face and a few closed ones: the ghost-fluid face term is
  // w_f / theta in both the operator and the update, so the liquid ends divergence free.
  Liquid a = damBreak(5);
  FaceWeights fw = constantWeights(32, 28, 24, 1.0f);
  std::mt19937 gen(13);
  std::uniform_real_distribution<float> d(0.5f, 2.0f);
  for (Array3f* arr : {&fw.x, &fw.y, &fw.z}) for (float& x : arr->data) x = d(gen);
  fw.y(20, 12, 5) = 0.0f;
  Liquid b = a;
  PressureProjector pm, pc;
  ProjectionOptions o;
  o.tolerance = 1e-9;
  pm.setOptions(o);
  o.method = ProjectionOptions::Method::Cholmod;
  pc.setOptions(o);
  const double before = maxLiquidDivergence(a);
  const ProjectionStats sm = pm.projectFreeSurface(a.g, a.phi, a.solid, a.bc, 0.01, 1000.0, a.u, a.v, a.w, a.p,
                                                   nullptr, nullptr, nullptr, nullptr, &fw);
  pc.projectFreeSurface(b.g, b.phi, b.solid, b.bc, 0.01, 1000.0, b.u, b.v, b.w, b.p, nullptr, nullptr, nullptr, nullptr, &fw);
  EXPECT_TRUE(sm.converged);
  // Float face velocities (|u| ~ 1, dx = 0.05) round the divergence to ~1e-5 1/s, ~1e-7 of before.
  EXPECT_LT(maxLiquidDivergence(a), 1e-6 * before);
  EXPECT_LT(maxLiquidDivergence(b), 1e-6 * before);
  double dp = 0, pmax = 0;
  for (std::size_t c = 0; c < a.p.size(); ++c) { dp = std::max(dp, double(std::fabs(a.p.data[c] - b.p.data[c]))); pmax = std::max(pmax, double(std::fabs(b.p.data[c]))); }
  EXPECT_LT(dp, 1e-5 * pmax);
  if (pm.liquidKinds()(20, 12, 5) == kF || pm.liquidKinds()(20, 11, 5) == kF) EXPECT_EQ(a.v(20, 12, 5), 0.0f);
}

}  // namespace
}  // namespace mb
