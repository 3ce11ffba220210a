// Checks of the rigid bodies (issue 5; Losasso et al. 2006 section V; Guendelman, Bridson, Fedkiw 2003):
// mass properties of closed surfaces against analytic values, a box resting on the ground, a block
// sliding down (or sticking on) an incline against the Coulomb acceleration, restitution of a bounce, a
// stack of three boxes coming to rest, a melting update keeping the motion, and determinism.
#include "engine/dynamics/rigid.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <numbers>
#include <vector>

#include "engine/mesh/marching_tets.h"
#include "engine/mesh/tet_mesh.h"

namespace mb {
namespace {

struct Surface {
  std::vector<Vec3d> v;
  std::vector<std::array<int, 3>> t;
};

// Flips triangles whose normal points towards `inside` (both test surfaces are star-shaped about it).
void orientOutward(Surface& s, const Vec3d& inside) {
  for (auto& t : s.t) {
    const Vec3d n = (s.v[t[1]] - s.v[t[0]]).cross(s.v[t[2]] - s.v[t[0]]);
    if (n.dot((s.v[t[0]] + s.v[t[1]] + s.v[t[2]]) / 3.0 - inside) < 0) std::swap(t[1], t[2]);
  }
}

// A box whose faces are split into n x n squares (two triangles each), vertices shared. Contact is found
// at surface vertices (vertex-in-SDF, Guendelman et al. 2003), so edge-on-edge support between stacked
// boxes needs vertices along the edges, as a body's embedded surface has at the mesh resolution.
Surface boxSurface(const Vec3d& half, int n = 1) {
  Surface s;
  std::map<std::array<long, 3>, int> ids;
  auto vertex = [&](const Vec3d& p) {
    const std::array<long, 3> key = {std::lround(p.x() * 1e9), std::lround(p.y() * 1e9), std::lround(p.z() * 1e9)};
    const auto it = ids.find(key);
    if (it != ids.end()) return it->second;
    s.v.push_back(p);
    return ids[key] = int(s.v.size()) - 1;
  };
  for (int axis = 0; axis < 3; ++axis)
    for (int side = -1; side <= 1; side += 2) {
      const int u = (axis + 1) % 3, w = (axis + 2) % 3;
      auto at = [&](int i, int j) {
        Vec3d p;
        p[axis] = side * half[axis];
        p[u] = half[u] * (-1 + 2.0 * i / n);
        p[w] = half[w] * (-1 + 2.0 * j / n);
        return vertex(p);
      };
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) {
          const int a = at(i, j), b = at(i + 1, j), c = at(i + 1, j + 1), d = at(i, j + 1);
          s.t.push_back({a, b, c});
          s.t.push_back({a, c, d});
        }
    }
  orientOutward(s, Vec3d::Zero());
  return s;
}

Surface icosphere(double r, int levels) {
  const double f = (1 + std::sqrt(5.0)) / 2;
  Surface s;
  s.v = {{-1, f, 0}, {1, f, 0}, {-1, -f, 0}, {1, -f, 0}, {0, -1, f}, {0, 1, f},
         {0, -1, -f}, {0, 1, -f}, {f, 0, -1}, {f, 0, 1}, {-f, 0, -1}, {-f, 0, 1}};
  s.t = {{0, 11, 5}, {0, 5, 1}, {0, 1, 7}, {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4}, {11, 10, 2},
         {10, 7, 6}, {7, 1, 8}, {3, 9, 4}, {3, 4, 2}, {3, 2, 6}, {3, 6, 8}, {3, 8, 9}, {4, 9, 5},
         {2, 4, 11}, {6, 2, 10}, {8, 6, 7}, {9, 8, 1}};
  for (auto& p : s.v) p.normalize();
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      const auto key = std::minmax(a, b);
      const auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      s.v.push_back((s.v[a] + s.v[b]).normalized());
      return mid[key] = int(s.v.size()) - 1;
    };
    std::vector<std::array<int, 3>> next;
    for (const auto& t : s.t) {
      const int a = midpoint(t[0], t[1]), b = midpoint(t[1], t[2]), c = midpoint(t[2], t[0]);
      next.push_back({t[0], a, c});
      next.push_back({t[1], b, a});
      next.push_back({t[2], c, b});
      next.push_back({a, b, c});
    }
    s.t = next;
  }
  // Vertex 0 straight down, so a drop lands on a single vertex under the centre.
  const Eigen::Quaterniond q = Eigen::Quaterniond::FromTwoVectors(s.v[0], -Vec3d::UnitY());
  for (auto& p : s.v) p = r * (q * p);
  orientOutward(s, Vec3d::Zero());
  return s;
}

RigidSdf analyticBox(const Vec3d& half) {
  RigidSdf s;
  s.shape.kind = ShapeKind::Box;
  s.shape.center.setZero();
  s.shape.halfExtents = half;
  return s;
}

// The same box as a cell-centred grid level set (as a body built from its embedded surface would have).
RigidSdf gridBox(const Vec3d& half, double dx) {
  RigidSdf s;
  s.analytic = false;
  const Vec3d lo = -half - Vec3d::Constant(4 * dx);
  s.grid.dx = dx;
  s.grid.origin = lo;
  s.grid.nx = int(std::ceil(-2 * lo.x() / dx));
  s.grid.ny = int(std::ceil(-2 * lo.y() / dx));
  s.grid.nz = int(std::ceil(-2 * lo.z() / dx));
  s.phi.resize(s.grid.nx, s.grid.ny, s.grid.nz);
  const ShapeDef box = analyticBox(half).shape;
  for (int k = 0; k < s.grid.nz; ++k)
    for (int j = 0; j < s.grid.ny; ++j)
      for (int i = 0; i < s.grid.nx; ++i) s.phi(i, j, k) = float(signedDistance(box, s.grid.cellCenter(i, j, k)));
  return s;
}

TEST(RigidMass, BoxMatchesAnalytic) {
  const Vec3d half(0.1, 0.2, 0.3), c(0.3, -0.2, 0.5);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.6, Vec3d(1, -2, 0.5).normalized()).toRotationMatrix();
  Surface s = boxSurface(half, 3);
  for (auto& p : s.v) p = R * p + c;
  const double rho = 917;
  const MassProperties mp = surfaceMassProperties(s.v, s.t, rho);
  const double m = rho * 8 * half.prod();
  EXPECT_NEAR(mp.mass, m, 1e-12 * m);
  EXPECT_NEAR((mp.centre - c).norm(), 0.0, 1e-12);
  const Eigen::Matrix3d Ib = (m / 3) * Vec3d(half.y() * half.y() + half.z() * half.z(),
                                             half.x() * half.x() + half.z() * half.z(),
                                             half.x() * half.x() + half.y() * half.y()).asDiagonal();
  const Eigen::Matrix3d I = R * Ib * R.transpose();
  EXPECT_LT((mp.inertia - I).norm(), 1e-10 * I.norm());
}

TEST(RigidMass, SphereMatchesAnalytic) {
  const double r = 0.5, rho = 1000;
  Surface s = icosphere(r, 5);
  const Vec3d c(1, 2, 3);
  for (auto& p : s.v) p += c;
  const MassProperties mp = surfaceMassProperties(s.v, s.t, rho);
  const double m = rho * 4.0 / 3.0 * std::numbers::pi * r * r * r;
  std::printf("icosphere %zu triangles: mass error %.2e, inertia error %.2e (relative)\n", s.t.size(),
              mp.mass / m - 1, mp.inertia(0, 0) / (0.4 * m * r * r) - 1);
  EXPECT_NEAR(mp.mass, m, 1e-3 * m);
  EXPECT_LT((mp.centre - c).norm(), 1e-9);
  const Eigen::Matrix3d I = 0.4 * m * r * r * Eigen::Matrix3d::Identity();
  EXPECT_LT((mp.inertia - I).norm(), 1e-3 * I.norm());
}

TEST(RigidMass, EmbeddedSurfaceOfTetMesh) {
  // The surface a melting solid hands over: marching tetrahedra on its red-green mesh.
  ShapeDef sphere;
  sphere.kind = ShapeKind::Sphere;
  sphere.radius = 0.2;
  sphere.center = Vec3d(0.01, 0.02, -0.01);
  const BccLattice lat = bccLatticeAround(Vec3d::Constant(-0.2), Vec3d::Constant(0.2), 0.04, 2, 1);
  const TetMesh mesh = buildTetMesh(lat, [&](const Vec3d& x) { return signedDistance(sphere, x); });
  const EmbeddedSurface es = marchingTetrahedra(mesh, mesh.nodePhi);
  const MassProperties mp = surfaceMassProperties(es.vertices, es.triangles, 1.0);
  EXPECT_NEAR(mp.volume, enclosedVolume(es.vertices, es.triangles), 1e-9 * mp.volume);
  const double V = 4.0 / 3.0 * std::numbers::pi * 0.008;
  EXPECT_NEAR(mp.volume, V, 0.01 * V);
  EXPECT_LT((mp.centre - sphere.center).norm(), 1e-3);
  EXPECT_NEAR(mp.inertia(1, 1), 0.4 * V * 0.04, 0.02 * 0.4 * V * 0.04);
}

RigidBodies oneBox(const Vec3d& half, const Vec3d& at, const Eigen::Quaterniond& q, double mu) {
  RigidBodies B;
  const Surface s = boxSurface(half);
  addRigidBody(B, s.v, s.t, analyticBox(half), 917, mu, 0.0, q, at);
  return B;
}

TEST(RigidContact, RestingBoxStaysPut) {
  const Vec3d half = Vec3d::Constant(0.1);
  RigidBodies B = oneBox(half, Vec3d(0.2, 0.1, -0.3), Eigen::Quaterniond::Identity(), 0.5);
  const std::vector<KinematicObject> ground = {groundPlane(0.0, 0.5)};
  RigidWorkspace ws;
  RigidParams p;
  const double dt = 1.0 / 240;
  const Vec3d x0 = B.x[0];
  double worst = 0;
  for (int step = 0; step < 2400; ++step) {
    p.time = step * dt;
    stepRigidBodies(B, p, ground, dt, ws);
    worst = std::max(worst, (B.x[0] - x0).norm());
  }
  std::printf("resting box: largest drift %.2e m over 10 s\n", worst);
  EXPECT_LT(worst, 1e-4);
  EXPECT_LT(B.q[0].angularDistance(Eigen::Quaterniond::Identity()), 1e-4);
}

// A box on a plane tilted by theta about z; returns its displacement along the slope after `seconds`
// and its final speed along the slope.
std::pair<double, double> slide(double theta, double mu, double seconds) {
  const Vec3d half(0.1, 0.05, 0.1);
  const Eigen::Quaterniond q(Eigen::AngleAxisd(theta, Vec3d::UnitZ()));
  const Vec3d n = q * Vec3d::UnitY(), down = q * Vec3d(-1, 0, 0);
  RigidBodies B = oneBox(half, half.y() * n, q, mu);
  KinematicObject plane;
  plane.shape.kind = ShapeKind::Plane;
  plane.shape.center.setZero();
  plane.shape.axis = n;
  plane.friction = mu;
  RigidWorkspace ws;
  RigidParams p;
  const double dt = 1.0 / 240;
  const Vec3d x0 = B.x[0];
  const int steps = int(std::lround(seconds / dt));
  for (int s = 0; s < steps; ++s) {
    p.time = s * dt;
    stepRigidBodies(B, p, {plane}, dt, ws);
  }
  return {(B.x[0] - x0).dot(down), B.v[0].dot(down)};
}

TEST(RigidContact, SlidingBlockHasCoulombAcceleration) {
  const double theta = 30 * std::numbers::pi / 180, mu = 0.3, T = 1.0;
  const double a = 9.81 * (std::sin(theta) - mu * std::cos(theta));
  const auto [dist, speed] = slide(theta, mu, T);
  std::printf("incline: a from speed %.4f, from distance %.4f, analytic %.4f m/s^2\n", speed / T,
              2 * dist / (T * T), a);
  EXPECT_NEAR(speed / T, a, 0.02 * a);
  EXPECT_NEAR(2 * dist / (T * T), a, 0.02 * a);
}

TEST(RigidContact, BlockSticksWhenFrictionHoldsIt) {
  const double theta = 20 * std::numbers::pi / 180;  // tan 20 deg = 0.36 < mu
  const auto [dist, speed] = slide(theta, 0.6, 2.0);
  EXPECT_LT(std::abs(dist), 1e-4);
  EXPECT_LT(std::abs(speed), 1e-4);
}

TEST(RigidContact, BoxRidesAMovingPlatform) {
  // A kinematic slab moving at 0.2 m/s in x (keyframed path) carries a box resting on it by friction.
  KinematicObject slab;
  slab.shape.kind = ShapeKind::Box;
  slab.shape.center = Vec3d(0, -0.05, 0);
  slab.shape.halfExtents = Vec3d(2, 0.05, 1);
  slab.path = {{0.0, Vec3d::Zero()}, {10.0, Vec3d(2, 0, 0)}};
  slab.friction = 0.5;
  EXPECT_LT((kinematicOffset(slab, 2.5) - Vec3d(0.5, 0, 0)).norm(), 1e-12);
  EXPECT_LT((kinematicVelocity(slab, 2.5) - Vec3d(0.2, 0, 0)).norm(), 1e-12);
  EXPECT_EQ(kinematicVelocity(slab, 11.0), Vec3d::Zero());
  const Vec3d half = Vec3d::Constant(0.1);
  RigidBodies B = oneBox(half, Vec3d(0, 0.1, 0), Eigen::Quaterniond::Identity(), 0.5);
  RigidWorkspace ws;
  RigidParams p;
  const double dt = 1.0 / 240;
  for (int step = 0; step < 480; ++step) {
    p.time = step * dt;
    stepRigidBodies(B, p, {slab}, dt, ws);
  }
  // Static friction holds it: it moves with the slab, on top of it.
  EXPECT_NEAR(B.v[0].x(), 0.2, 1e-3);
  EXPECT_NEAR(B.x[0].y(), 0.1, 1e-3);
  EXPECT_NEAR(B.x[0].x(), kinematicOffset(slab, 2.0).x(), 0.02);
}

TEST(RigidCollision, RestitutionSetsBounceHeight) {
  const double r = 0.1, h = 1.0, e = 0.5;
  const Surface s = icosphere(r, 2);
  RigidSdf sdf;
  sdf.shape.kind = ShapeKind::Sphere;
  sdf.shape.radius = r;
  RigidBodies B;
  addRigidBody(B, s.v, s.t, sdf, 917, 0.5, e, Eigen::Quaterniond::Identity(), Vec3d(0, h + r, 0));
  RigidWorkspace ws;
  RigidParams p;
  const double dt = 1.0 / 240;
  bool bounced = false;
  double apex = 0;
  for (int step = 0; step < 480; ++step) {
    p.time = step * dt;
    stepRigidBodies(B, p, {groundPlane()}, dt, ws);
    if (B.v[0].y() > 0) bounced = true;
    if (bounced) apex = std::max(apex, B.x[0].y() - r);
  }
  ASSERT_TRUE(bounced);
  std::printf("bounce apex %.4f m, e^2 h = %.4f m\n", apex, e * e * h);
  EXPECT_NEAR(apex, e * e * h, 0.05 * e * e * h);
}

// A box that lands flat on a face meets the ground at all the face's vertices at once: the impulses of one
// collision must act together. Dropped from 0.5 m (3.1 m/s at impact) with e = 0 it stops on the ground
// without bouncing or turning; with e = 0.5 it bounces to e^2 h, still without turning. Applied one vertex
// after the other, the first vertex's impulse turned the box about that corner: with e = 0 it left the
// ground at 0.5 m/s spinning at 20 rad/s (the Fig. 13 cube thrown against the domain's wall).
TEST(RigidCollision, ABoxLandingFlatStopsOrBouncesWithoutTurning) {
  const double h = 0.5;
  const Vec3d half = Vec3d::Constant(0.05);
  const Surface s = boxSurface(half, 4);
  for (const double e : {0.0, 0.5}) {
    RigidBodies B;
    addRigidBody(B, s.v, s.t, analyticBox(half), 917, 0.5, e, Eigen::Quaterniond::Identity(), Vec3d(0, h + half.y(), 0));
    RigidWorkspace ws;
    RigidParams p;
    const double dt = 1.0 / 240;
    bool landed = false;
    double apex = 0, spin = 0, rebound = 0;
    for (int step = 0; step < 240; ++step) {
      p.time = step * dt;
      const double vy = B.v[0].y();
      stepRigidBodies(B, p, {groundPlane()}, dt, ws);
      if (!landed && B.v[0].y() > vy + 1.0) landed = true;  // the impact: gravity alone lowers vy
      if (landed) {
        apex = std::max(apex, B.x[0].y() - half.y());
        spin = std::max(spin, B.omega[0].norm());
        rebound = std::max(rebound, B.v[0].y());
      }
    }
    ASSERT_TRUE(landed);
    std::printf("box landing flat, e = %.1f: rebound %.3f m/s (e v = %.3f), apex %.4f m (e^2 h = %.4f), spin %.2e rad/s, "
                "at the end %.4f m above the ground\n", e, rebound, e * std::sqrt(2 * 9.81 * h), apex, e * e * h, spin,
                B.x[0].y() - half.y());
    EXPECT_LT(spin, 1e-3);
    if (e == 0.0) {
      EXPECT_LT(rebound, 0.05);
      EXPECT_NEAR(B.x[0].y(), half.y(), 1e-3);  // at rest on the ground
    } else {
      EXPECT_NEAR(apex, e * e * h, 0.05 * e * e * h);
    }
  }
}

RigidBodies stackOfThree() {
  RigidBodies B;
  const Vec3d half = Vec3d::Constant(0.1);
  const Surface s = boxSurface(half, 8);
  for (int i = 0; i < 3; ++i) {
    // Small gaps and offsets so that the boxes fall onto each other; the upper two use grid level sets.
    const Vec3d at(0.01 * i, 0.1 + i * 0.205, -0.007 * i);
    const Eigen::Quaterniond q(Eigen::AngleAxisd(0.05 * i, Vec3d::UnitY()));
    addRigidBody(B, s.v, s.t, i == 0 ? analyticBox(half) : gridBox(half, 0.01), 917, 0.6, 0.2, q, at);
  }
  return B;
}

TEST(RigidStack, ThreeBoxesComeToRest) {
  RigidBodies B = stackOfThree();
  RigidWorkspace ws;
  RigidParams p;
  const double dt = 1.0 / 240;
  double lateSpeed = 0;
  const int steps = 720;
  for (int step = 0; step < steps; ++step) {
    p.time = step * dt;
    stepRigidBodies(B, p, {groundPlane(0.0, 0.6)}, dt, ws);
    if (step >= steps - 240)
      for (std::size_t b = 0; b < 3; ++b)
        lateSpeed = std::max({lateSpeed, B.v[b].norm(), 0.1 * B.omega[b].norm()});
  }
  std::printf("stack: heights %.4f %.4f %.4f, largest speed in the last second %.2e m/s\n", B.x[0].y(),
              B.x[1].y(), B.x[2].y(), lateSpeed);
  EXPECT_LT(lateSpeed, 1e-3);
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(B.x[i].y(), 0.1 + 0.2 * i, 5e-3) << "box " << i;
    // Still upright: body y axis stays vertical.
    EXPECT_GT((B.q[i] * Vec3d::UnitY()).y(), 0.999) << "box " << i;
  }
}

TEST(RigidStack, SameResultAtOneAndTwoThreads) {
  auto run = [](int threads) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
    RigidBodies B = stackOfThree();
    RigidWorkspace ws;
    RigidParams p;
    for (int step = 0; step < 120; ++step) {
      p.time = step / 240.0;
      stepRigidBodies(B, p, {groundPlane(0.0, 0.6)}, 1.0 / 240, ws);
    }
    return B;
  };
  const RigidBodies a = run(1), b = run(2);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(a.x[i], b.x[i]);
    EXPECT_EQ(a.v[i], b.v[i]);
    EXPECT_EQ(a.omega[i], b.omega[i]);
  }
}

TEST(RigidMelt, SurfaceUpdateKeepsTheMotion) {
  const Vec3d half = Vec3d::Constant(0.1);
  RigidBodies B = oneBox(half, Vec3d(1, 2, 3), Eigen::Quaterniond(Eigen::AngleAxisd(0.4, Vec3d::UnitX())), 0.5);
  B.v[0] = Vec3d(0.5, 0, 0);
  B.omega[0] = Vec3d(0, 0, 2);
  const double m0 = B.mass[0];
  // The lower half melted away: the new surface is the upper half, in body space.
  Surface upper = boxSurface(Vec3d(0.1, 0.05, 0.1));
  for (auto& p : upper.v) p.y() += 0.05;
  const Vec3d worldOfNewCentre = rigidWorldPoint(B, 0, Vec3d(0, 0.05, 0));
  const Vec3d velocityThere = B.v[0] + B.omega[0].cross(worldOfNewCentre - B.x[0]);
  const Vec3d omega0 = B.omega[0];
  const Eigen::Quaterniond q0 = B.q[0];
  // Every point of what is left keeps its place and its velocity: sample the remaining half's corners.
  std::vector<Vec3d> where, moving;
  for (const Vec3d& p : upper.v) {
    where.push_back(rigidWorldPoint(B, 0, p));
    moving.push_back(B.v[0] + B.omega[0].cross(where.back() - B.x[0]));
  }
  updateRigidSurface(B, 0, upper.v, upper.t);
  EXPECT_NEAR(B.mass[0], 0.5 * m0, 1e-12 * m0);
  EXPECT_LT((B.x[0] - worldOfNewCentre).norm(), 1e-12);
  EXPECT_LT((B.v[0] - velocityThere).norm(), 1e-12);
  // The spin is the material's, not the momentum's: omega and the orientation are unchanged (conserving
  // the angular momentum with the smaller inertia would spin the remaining half up).
  EXPECT_EQ(B.omega[0], omega0);
  EXPECT_EQ(B.q[0].coeffs(), q0.coeffs());
  double worst = 0;
  for (std::size_t k = 0; k < upper.v.size(); ++k) {
    const Vec3d x = rigidWorldPoint(B, 0, B.vertices[k]);
    worst = std::max({worst, (x - where[k]).norm(), (B.v[0] + B.omega[0].cross(x - B.x[0]) - moving[k]).norm()});
  }
  EXPECT_LT(worst, 1e-12);
  // The body-space surface is re-centred and the SDF frame follows it: body-space vertex + sdfOffset is
  // the vertex's place in the frame the SDF was built in (here the old body space, centred on the box).
  for (std::size_t k = 0; k < upper.v.size(); ++k)
    EXPECT_LT((B.vertices[k] + B.sdfOffset[0] - upper.v[k]).norm(), 1e-12);
  EXPECT_NEAR(B.inertiaBody[0](1, 1), 0.5 * m0 / 3 * 2 * 0.01, 1e-12 * m0);
}

}  // namespace
}  // namespace mb
