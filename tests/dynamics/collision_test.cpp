// Cloth collisions (issue 5; Bridson, Fedkiw, Anderson 2002): closest-point primitives, continuous
// point-triangle and edge-edge impact times against configurations with known answers, the spatial
// hash and the box tree against brute force, and whole-cloth cases: a sheet dropped over a sphere drapes with no
// self-intersection and no vertex inside the sphere; a sheet thrown fast through a pinned sheet is
// stopped by the continuous pass; two sheets in fast common motion (the broad phase's moving frame)
// still collide; bit-identical results at 1 and 2 threads.
#include "engine/dynamics/collision.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cstdio>
#include <random>
#include <set>

#include "engine/dynamics/cloth.h"
#include "tests/support/self_intersections.h"

namespace mb {
namespace {

using P4 = std::array<Vec3d, 4>;

TEST(CollisionPrimitives, ClosestPointTriangleRegions) {
  const Vec3d a(0, 0, 0), b(1, 0, 0), c(0, 1, 0);
  auto r = closestPointTriangle(Vec3d(0.2, 0.3, 0.5), a, b, c);  // face
  EXPECT_NEAR(r.distance, 0.5, 1e-15);
  EXPECT_NEAR(r.bary[1], 0.2, 1e-15);
  EXPECT_NEAR(r.bary[2], 0.3, 1e-15);
  r = closestPointTriangle(Vec3d(-1, -1, 0), a, b, c);  // vertex a
  EXPECT_NEAR(r.distance, std::sqrt(2.0), 1e-15);
  EXPECT_EQ(r.bary[0], 1.0);
  r = closestPointTriangle(Vec3d(1, 1, 0), a, b, c);  // hypotenuse midpoint
  EXPECT_NEAR(r.distance, std::sqrt(0.5), 1e-15);
  EXPECT_NEAR(r.bary[1], 0.5, 1e-15);
  EXPECT_NEAR(r.bary[2], 0.5, 1e-15);
  const auto s = closestSegmentSegment(Vec3d(0, 0, 0), Vec3d(1, 0, 0), Vec3d(0.25, -1, 2), Vec3d(0.25, 1, 2));
  EXPECT_NEAR(s.distance, 2.0, 1e-15);
  EXPECT_NEAR(s.s, 0.25, 1e-15);
  EXPECT_NEAR(s.t, 0.5, 1e-15);
  const auto par = closestSegmentSegment(Vec3d(0, 0, 0), Vec3d(1, 0, 0), Vec3d(2, 1, 0), Vec3d(3, 1, 0));
  EXPECT_NEAR(par.distance, std::sqrt(2.0), 1e-15);
}

TEST(CollisionPrimitives, PointThroughTriangle) {
  const P4 x0{Vec3d(0.2, 0.3, 1), Vec3d(0, 0, 0), Vec3d(1, 0, 0), Vec3d(0, 1, 0)};
  P4 x1 = x0;
  x1[0].z() = -3;  // crosses z = 0 at a quarter of the step
  Impact im = pointTriangleImpact(x0, x1, 1e-6);
  ASSERT_TRUE(im.hit);
  EXPECT_NEAR(im.time, 0.25, 1e-12);
  EXPECT_NEAR(im.normal.z(), 1.0, 1e-12);  // from the triangle to the point's starting side
  EXPECT_NEAR(im.w[2], -0.2, 1e-12);
  EXPECT_NEAR(im.w[3], -0.3, 1e-12);
  // The triangle moving up into a still point, at t = 0.6.
  P4 y0{Vec3d(0.2, 0.2, 0.6), Vec3d(0, 0, 0), Vec3d(1, 0, 0), Vec3d(0, 1, 0)};
  P4 y1 = y0;
  for (int k = 1; k < 4; ++k) y1[k].z() = 1.0;
  im = pointTriangleImpact(y0, y1, 1e-6);
  ASSERT_TRUE(im.hit);
  EXPECT_NEAR(im.time, 0.6, 1e-12);
  // Past the triangle's edge: coplanar at t = 0.25 but outside it.
  P4 z0 = x0, z1 = x1;
  z0[0].x() = z1[0].x() = 0.9;
  z0[0].y() = z1[0].y() = 0.9;
  EXPECT_FALSE(pointTriangleImpact(z0, z1, 1e-6).hit);
  // Moving away: no collision although it starts on the triangle.
  P4 w0 = x0, w1 = x0;
  w0[0].z() = 0;
  w1[0].z() = 1;
  EXPECT_FALSE(pointTriangleImpact(w0, w1, 1e-6).hit);
}

TEST(CollisionPrimitives, RotatingTriangleSweepsAPoint) {
  // Triangle hinged on the x axis turns from z = 0 up to the plane y = z (45 degrees, linear motion of
  // its far vertex); a still point at (0.2, 0.5, 0.25) is hit when the far vertex reaches (0, 1, 1) t.
  // Coplanarity: plane through the x axis and (0, 1, t) holds the point when 0.25 = 0.5 t -> t = 0.5.
  const P4 x0{Vec3d(0.2, 0.5, 0.25), Vec3d(0, 0, 0), Vec3d(1, 0, 0), Vec3d(0, 1, 0)};
  P4 x1 = x0;
  x1[3] = Vec3d(0, 1, 1);
  const Impact im = pointTriangleImpact(x0, x1, 1e-6);
  ASSERT_TRUE(im.hit);
  EXPECT_NEAR(im.time, 0.5, 1e-10);
}

TEST(CollisionPrimitives, EdgeThroughEdge) {
  const P4 x0{Vec3d(-1, 0.3, 1), Vec3d(1, 0.3, 1), Vec3d(0.2, -1, 0), Vec3d(0.2, 1, 0)};
  P4 x1 = x0;
  x1[0].z() = x1[1].z() = -1;  // crosses at the half step
  Impact im = edgeEdgeImpact(x0, x1, 1e-6);
  ASSERT_TRUE(im.hit);
  EXPECT_NEAR(im.time, 0.5, 1e-12);
  EXPECT_NEAR(im.w[1], 0.6, 1e-12);   // s = 0.6 along the first edge (x = 0.2)
  EXPECT_NEAR(im.w[3], -0.65, 1e-12); // t = 0.65 along the second (y = 0.3)
  EXPECT_NEAR(im.normal.z(), 1.0, 1e-12);
  // Tilted motion: one end faster, coplanar when 1 - 3t (at x = 0.2: 1 - t(2 + 0.6 * 2)) = 0.
  P4 y1 = x0;
  y1[0].z() = -1;
  y1[1].z() = -3;
  im = edgeEdgeImpact(x0, y1, 1e-6);
  ASSERT_TRUE(im.hit);
  // z at s = 0.6: 1 - t (2 + 0.6 * 2) = 0 -> t = 1 / 3.2.
  EXPECT_NEAR(im.time, 1.0 / 3.2, 1e-10);
  // Passing beside the other edge's end: no collision.
  P4 m0 = x0, m1 = x1;
  for (int k = 2; k < 4; ++k) { m0[k].y() += 2.5; m1[k].y() += 2.5; }
  EXPECT_FALSE(edgeEdgeImpact(m0, m1, 1e-6).hit);
  // Parallel edges sliding past one another at a distance: no collision.
  const P4 p0{Vec3d(0, 0, 0), Vec3d(1, 0, 0), Vec3d(0, 0.1, 0), Vec3d(1, 0.1, 0)};
  P4 p1 = p0;
  p1[0].x() += 2;
  p1[1].x() += 2;
  EXPECT_FALSE(edgeEdgeImpact(p0, p1, 1e-6).hit);
}

TEST(SpatialHash, MatchesBruteForce) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> U(-1, 1), S(0, 0.1);
  std::vector<Vec3d> lo(2000), hi(2000);
  for (std::size_t i = 0; i < lo.size(); ++i) {
    lo[i] = Vec3d(U(rng), U(rng), U(rng));
    hi[i] = lo[i] + Vec3d(S(rng), S(rng), S(rng));
  }
  hi[5] = lo[5] + Vec3d(1.5, 0.1, 0.1);  // one long box sets the cell size
  SpatialHash h;
  buildSpatialHash(h, lo, hi, 0.05);
  for (int q = 0; q < 200; ++q) {
    const Vec3d a(U(rng), U(rng), U(rng)), b = a + Vec3d(S(rng), S(rng), S(rng)) * 3;
    std::multiset<int> got, want;
    querySpatialHash(h, a, b, [&](int id) { got.insert(id); });
    for (std::size_t i = 0; i < lo.size(); ++i)
      if ((lo[i].array() <= b.array()).all() && (hi[i].array() >= a.array()).all()) want.insert(int(i));
    ASSERT_EQ(got, want);
  }
}

TEST(BoxTree, OverlappingPairsMatchBruteForce) {
  // Boxes along a crumpled strip (clustered, like a cloth's primitives) plus a few long ones.
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> U(-1, 1), S(0, 0.06);
  auto boxes = [&](int n, std::vector<Vec3d>& lo, std::vector<Vec3d>& hi, std::vector<Vec3d>& c) {
    lo.resize(n);
    hi.resize(n);
    c.resize(n);
    for (int i = 0; i < n; ++i) {
      const double s = double(i) / n;
      lo[i] = Vec3d(std::sin(9 * s), std::cos(7 * s), s) + 0.1 * Vec3d(U(rng), U(rng), U(rng));
      hi[i] = lo[i] + Vec3d(S(rng), S(rng), S(rng));
      c[i] = 0.5 * (lo[i] + hi[i]);
    }
    hi[n / 3] = lo[n / 3] + Vec3d(0.9, 0.05, 0.05);
  };
  std::vector<Vec3d> alo, ahi, ac, blo, bhi, bc;
  boxes(1500, alo, ahi, ac);
  boxes(900, blo, bhi, bc);
  BoxTree ta, tb;
  buildBoxTree(ta, ac, 4);
  buildBoxTree(tb, bc, 3);
  // The topology comes from the centres; boxes moved after the build must still be found.
  for (std::size_t i = 0; i < alo.size(); i += 7) {
    alo[i] += Vec3d(0.3, 0, 0);
    ahi[i] += Vec3d(0.3, 0, 0);
  }
  refitBoxTree(ta, alo, ahi);
  refitBoxTree(tb, blo, bhi);
  auto overlap = [](const Vec3d& a0, const Vec3d& a1, const Vec3d& b0, const Vec3d& b1) {
    return (a0.array() <= b1.array()).all() && (b0.array() <= a1.array()).all();
  };
  std::multiset<std::pair<int, int>> got, want;
  overlappingPairs(ta, tb, false, [&](int a, int b) { got.insert({a, b}); });
  for (std::size_t a = 0; a < alo.size(); ++a)
    for (std::size_t b = 0; b < blo.size(); ++b)
      if (overlap(alo[a], ahi[a], blo[b], bhi[b])) want.insert({int(a), int(b)});
  EXPECT_GT(want.size(), 200u);
  EXPECT_EQ(got, want);
  // Self: every unordered pair once.
  got.clear();
  want.clear();
  overlappingPairs(ta, ta, true, [&](int a, int b) { got.insert({std::min(a, b), std::max(a, b)}); });
  for (std::size_t a = 0; a < alo.size(); ++a)
    for (std::size_t b = a + 1; b < alo.size(); ++b)
      if (overlap(alo[a], ahi[a], alo[b], ahi[b])) want.insert({int(a), int(b)});
  EXPECT_GT(want.size(), 200u);
  EXPECT_EQ(got, want);
}

// --- Whole-cloth checks --------------------------------------------------------------------------

struct Sheet {
  std::vector<Vec3d> x;
  std::vector<std::array<int, 3>> tris;
  int n = 0;
  int corner(int i, int j) const { return j * (n + 1) + i; }
};

// BCS sheet (four triangles per square around its centre node), horizontal, from `origin`.
Sheet bcsSheet(int n, double size, const Vec3d& origin) {
  Sheet s;
  s.n = n;
  const double h = size / n;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) s.x.push_back(origin + h * Vec3d(i, 0, j));
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const int c = int(s.x.size());
      s.x.push_back(origin + h * Vec3d(i + 0.5, 0, j + 0.5));
      const int a = s.corner(i, j), b = s.corner(i + 1, j), d = s.corner(i + 1, j + 1), e = s.corner(i, j + 1);
      s.tris.push_back({a, b, c});
      s.tris.push_back({b, d, c});
      s.tris.push_back({d, e, c});
      s.tris.push_back({e, a, c});
    }
  return s;
}

// The intersection checker is shared with the engine's drape test (tests/support/self_intersections.h).
using test::selfIntersections;

TEST(ClothCollision, IntersectionCheckFindsACrossing) {
  // The checker itself: two triangles through one another are found, two apart are not.
  const std::vector<Vec3d> x{Vec3d(0, 0, 0), Vec3d(1, 0, 0), Vec3d(0, 1, 0),
                             Vec3d(0.2, 0.2, -0.5), Vec3d(0.2, 0.2, 0.5), Vec3d(0.3, -0.6, 0.1)};
  EXPECT_EQ(selfIntersections(x, {{0, 1, 2}, {3, 4, 5}}), 1);
  std::vector<Vec3d> y = x;
  for (int k = 3; k < 6; ++k) y[k].z() += 2;
  EXPECT_EQ(selfIntersections(y, {{0, 1, 2}, {3, 4, 5}}), 0);
}

ClothParams drapeParams() {
  ClothParams p;
  p.stretchStiffness = 500;
  p.poissonRatio = 0.3;
  p.bendingStiffness = 2e-5;
  p.massDamping = 0.5;
  p.cgTolerance = 1e-4;
  p.collision.thickness = 0.006;
  p.collision.obstacleThickness = 0.006;
  p.collision.repulsionStiffness = 50;
  p.collision.friction = 0.3;
  return p;
}

TEST(ClothCollision, SheetDrapesOverSphereWithoutIntersections) {
  const int n = 24;
  Sheet s = bcsSheet(n, 1.0, Vec3d(-0.5, 0.36, -0.5));
  ClothBody b = makeClothBody(s.x, s.tris, 0.2);
  ShapeDef sphere;
  sphere.kind = ShapeKind::Sphere;
  sphere.center = Vec3d::Zero();
  sphere.radius = 0.3;
  const std::vector<ShapeDef> obstacles{sphere};
  const ClothParams p = drapeParams();
  ClothWorkspace ws;
  int failsafe = 0, maxZones = 0, proximity = 0, collisions = 0;
  for (int step = 0; step < 240; ++step) {
    const ClothStepStats st = stepCloth(b, p, obstacles, 1.0 / 200, ws);
    failsafe += st.collision.failsafeStop;
    maxZones = std::max(maxZones, st.collision.impactZones);
    proximity += st.collision.proximityPairs;
    collisions += st.collision.collisions;
  }
  double minPhi = 1e9, minY = 1e9;
  for (const Vec3d& x : b.x) {
    minPhi = std::min(minPhi, signedDistance(sphere, x));
    minY = std::min(minY, x.y());
  }
  std::printf("drape: min phi %.4g m, lowest point %.3f m, proximity pairs %d, CCD collisions %d, max zones %d, "
              "failsafe stops %d\n", minPhi, minY, proximity, collisions, maxZones, failsafe);
  EXPECT_GT(minPhi, 0.0);
  EXPECT_LT(minY, -0.1);  // it draped: the free corners hang below the sphere's equator
  EXPECT_EQ(selfIntersections(b.x, b.tris), 0);
  EXPECT_EQ(failsafe, 0);   // the impact zones converged every step
  EXPECT_GT(proximity, 0);  // the folds came into contact, so the self-collision passes were exercised
}

// A small sheet thrown down at 20 m/s onto a sheet pinned at its border; returns how far the lower
// sheet's centre was pushed down. Asserts, every step, no self-intersection and the upper centre above
// the lower one.
double fastSheet(int impulseIterations, int* zonesSeen) {
  // A small sheet thrown down at 20 m/s onto a pinned sheet: 0.1 m per step, far beyond the thickness,
  // so only the continuous pass (impulses, then impact zones) can keep them apart.
  Sheet lower = bcsSheet(8, 0.4, Vec3d(-0.2, 0, -0.2));
  Sheet upper = bcsSheet(4, 0.2, Vec3d(-0.1, 0.05, -0.1));
  std::vector<Vec3d> x = lower.x;
  std::vector<std::array<int, 3>> tris = lower.tris;
  const int off = int(x.size());
  x.insert(x.end(), upper.x.begin(), upper.x.end());
  for (auto t : upper.tris) tris.push_back({t[0] + off, t[1] + off, t[2] + off});
  ClothBody b = makeClothBody(x, tris, 0.2);
  for (int j = 0; j <= 8; ++j)
    for (int i = 0; i <= 8; ++i) b.pinned[lower.corner(i, j)] = (i == 0 || j == 0 || i == 8 || j == 8);
  for (std::size_t i = off; i < b.x.size(); ++i) b.v[i] = Vec3d(0, -20, 0);
  ClothParams p = drapeParams();
  p.collision.thickness = 0.004;
  p.collision.impulseIterations = impulseIterations;
  ClothWorkspace ws;
  int hits = 0;
  // The upper sheet's centre stays above the lower sheet's centre, which it pushes down.
  const int lowerCentre = lower.corner(4, 4), upperCentre = off + upper.corner(2, 2);
  double minLower = 0;
  for (int step = 0; step < 20; ++step) {
    const ClothStepStats st = stepCloth(b, p, {}, 1.0 / 200, ws);
    hits += st.collision.collisions;
    *zonesSeen = std::max(*zonesSeen, st.collision.impactZones);
    minLower = std::min(minLower, b.x[lowerCentre].y());
    EXPECT_GT(b.x[upperCentre].y(), b.x[lowerCentre].y()) << "step " << step;
    EXPECT_EQ(selfIntersections(b.x, b.tris), 0) << "step " << step;
  }
  EXPECT_GT(hits, 0);
  std::printf("fast sheet (%d impulse passes): %d collisions, lower sheet pushed down to %.4g m, up to %d zones\n",
              impulseIterations, hits, minLower, *zonesSeen);
  return minLower;
}

TEST(ClothCollision, FastSheetDoesNotPassThroughAPinnedSheet) {
  // 0.1 m per step, far beyond the thickness: only the continuous pass can keep the sheets apart.
  int zones = 0;
  const double minLower = fastSheet(5, &zones);
  // It carried its momentum into the lower sheet (a trampoline: pinned at its border, it throws the
  // upper sheet back up) instead of passing through it.
  EXPECT_LT(minLower, -0.05);
}

TEST(ClothCollision, ImpactZonesAloneKeepSheetsApart) {
  // No pairwise impulses: every collision goes straight to rigid impact zones (BFA02 7.4), the
  // fail-safe, which must keep the sheets apart by itself.
  int zones = 0;
  fastSheet(0, &zones);
  EXPECT_GT(zones, 0);
}

TEST(ClothCollision, FastCommonMotionDoesNotHideACollision) {
  // Two sheets flying sideways at 25 m/s (0.25 m per step, many edge lengths) while the upper one
  // drops onto the lower at 3 m/s (0.03 m per step, five times their gap). The broad phase works in a
  // frame moving with the mean velocity; the collision must be found and resolved all the same.
  Sheet lower = bcsSheet(6, 0.3, Vec3d(-0.15, 0, -0.15));
  Sheet upper = bcsSheet(4, 0.2, Vec3d(-0.1, 0.006, -0.1));
  std::vector<Vec3d> x = lower.x;
  std::vector<std::array<int, 3>> tris = lower.tris;
  const int off = int(x.size());
  x.insert(x.end(), upper.x.begin(), upper.x.end());
  for (auto t : upper.tris) tris.push_back({t[0] + off, t[1] + off, t[2] + off});
  const ClothBody b = makeClothBody(x, tris, 0.2);
  std::vector<Vec3d> v(x.size(), Vec3d(25, 0, 0));
  for (std::size_t i = off; i < x.size(); ++i) v[i].y() = -3;
  std::vector<double> invMass(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) invMass[i] = 1 / b.mass[i];
  ClothCollisionParams p;
  p.thickness = 0.002;
  ClothCollisionWorkspace ws;
  const double dt = 0.01;
  const ClothCollisionStats st = resolveClothCollisions(x, v, invMass, tris, b.edges, {}, dt, p, ws);
  EXPECT_GT(st.collisions, 0);
  EXPECT_FALSE(st.failsafeStop);
  std::vector<Vec3d> x1(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) x1[i] = x[i] + dt * v[i];
  EXPECT_EQ(selfIntersections(x1, tris), 0);
  // The upper sheet's centre ends above the lower one's (pushed down, not passed through), and the
  // common motion is kept: impulses and rigid zones conserve momentum, so p_x is unchanged.
  EXPECT_GT(x1[off + upper.corner(2, 2)].y(), x1[lower.corner(3, 3)].y());
  EXPECT_LT(x1[off + upper.corner(2, 2)].y(), 0.006);  // it did move down towards the lower sheet
  double px = 0, px0 = 0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    px += b.mass[i] * v[i].x();
    px0 += b.mass[i] * 25;
  }
  EXPECT_NEAR(px, px0, 1e-9 * px0);
}

// Normal cones (collision.cpp): a flat sheet is one flat patch, so the broad phase reports nothing;
// a sheet folded over itself (one connected mesh, both layers flat) is not flat as a whole, and its
// upper layer driven down through the lower one is stopped all the same.
TEST(ClothCollision, FlatPatchesAreSkippedButAFoldedSheetStillCollides) {
  ClothCollisionParams p;
  p.thickness = 0.004;
  const double dt = 0.01;
  {
    Sheet s = bcsSheet(16, 1.0, Vec3d::Zero());
    const ClothBody b = makeClothBody(s.x, s.tris, 0.2);
    std::vector<Vec3d> v(s.x.size(), Vec3d(0.3, -0.2, 0.1));  // any common motion keeps it flat
    const std::vector<double> invMass(s.x.size(), 1.0);
    ClothCollisionWorkspace ws;
    const ClothCollisionStats st = resolveClothCollisions(s.x, v, invMass, s.tris, b.edges, {}, dt, p, ws);
    EXPECT_EQ(st.flatNodes, 1);
    EXPECT_EQ(st.candidatePairs, 0);
    EXPECT_EQ(st.collisions, 0);
  }
  // Fold x in [0, 1] at x = 0.4 around a half circle of radius r: the upper layer lies at y = 2 r.
  Sheet s = bcsSheet(32, 1.0, Vec3d::Zero());
  const double r = 0.02, arc = std::numbers::pi * r, x0 = 0.4;
  std::vector<Vec3d> x(s.x.size()), v(s.x.size(), Vec3d::Zero());
  for (std::size_t i = 0; i < x.size(); ++i) {
    const double m = s.x[i].x(), z = s.x[i].z();
    if (m <= x0) {
      x[i] = Vec3d(m, 0, z);
    } else if (m <= x0 + arc) {
      const double th = (m - x0) / r;
      x[i] = Vec3d(x0 + r * std::sin(th), r - r * std::cos(th), z);
    } else {
      x[i] = Vec3d(x0 - (m - x0 - arc), 2 * r, z);
      // Driven through the lower layer within the step, by twice the gap.
      if (m > x0 + arc + 0.1) v[i] = Vec3d(0, -4 * r / dt, 0);
    }
  }
  const ClothBody b = makeClothBody(x, s.tris, 0.2);
  std::vector<double> invMass(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) invMass[i] = 1 / b.mass[i];
  ClothCollisionWorkspace ws;
  const ClothCollisionStats st = resolveClothCollisions(x, v, invMass, s.tris, b.edges, {}, dt, p, ws);
  std::printf("folded sheet: %d collisions, %d candidate pairs, %d flat patches skipped, %d zones\n", st.collisions,
              st.candidatePairs, st.flatNodes, st.impactZones);
  EXPECT_GT(st.collisions, 0);
  EXPECT_GT(st.flatNodes, 1);
  std::vector<Vec3d> x1(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) x1[i] = x[i] + dt * v[i];
  EXPECT_EQ(selfIntersections(x1, s.tris), 0);
}

std::vector<Vec3d> drapeAtThreads(int threads) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
  Sheet s = bcsSheet(12, 0.8, Vec3d(-0.4, 0.33, -0.4));
  ClothBody b = makeClothBody(s.x, s.tris, 0.2);
  ShapeDef sphere;
  sphere.radius = 0.3;
  ClothParams p = drapeParams();
  p.grain = 64;
  p.collision.grain = 64;
  ClothWorkspace ws;
  for (int step = 0; step < 80; ++step) stepCloth(b, p, {sphere}, 1.0 / 200, ws);
  return b.x;
}

TEST(ClothCollision, SameResultAtOneAndTwoThreads) {
  const std::vector<Vec3d> a = drapeAtThreads(1), c = drapeAtThreads(2);
  ASSERT_EQ(a.size(), c.size());
  for (std::size_t i = 0; i < a.size(); ++i) ASSERT_TRUE(a[i] == c[i]) << i;
}

}  // namespace
}  // namespace mb
