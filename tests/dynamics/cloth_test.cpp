// Thin shell dynamics (issue 5; Losasso et al. 2006 section III shells): corotated membrane and
// dihedral bending forces against their energy, a flat sheet without bending force, a folded sheet
// that unfolds, a sheet hanging from its four corners whose sag converges under refinement and comes
// to rest, an undamped swinging sheet whose energy does not grow, and the engine's shell mesh mapped
// to a cloth body.
#include "engine/dynamics/cloth.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <random>

namespace mb {
namespace {

// A BCS sheet (the paper's unrefined lattice, Fig. 2): n x n squares of a size x size sheet, each
// with its centre node and four triangles, lying in the plane spanned by u and w from `origin`.
struct Sheet {
  std::vector<Vec3d> x;
  std::vector<std::array<int, 3>> tris;
  int n = 0;
  int corner(int i, int j) const { return j * (n + 1) + i; }
  int centreNode() const { return corner(n / 2, n / 2); }
};

Sheet bcsSheet(int n, double size, const Vec3d& origin, const Vec3d& u, const Vec3d& w) {
  Sheet s;
  s.n = n;
  const double h = size / n;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) s.x.push_back(origin + h * (i * u + j * w));
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const int c = int(s.x.size());
      s.x.push_back(origin + h * ((i + 0.5) * u + (j + 0.5) * w));
      const int a = s.corner(i, j), b = s.corner(i + 1, j), d = s.corner(i + 1, j + 1), e = s.corner(i, j + 1);
      s.tris.push_back({a, b, c});
      s.tris.push_back({b, d, c});
      s.tris.push_back({d, e, c});
      s.tris.push_back({e, a, c});
    }
  return s;
}

ClothParams quietParams() {
  ClothParams p;
  p.collision.selfCollision = false;
  return p;
}

TEST(Cloth, ForcesAreMinusTheEnergyGradient) {
  Sheet s = bcsSheet(3, 1.0, Vec3d::Zero(), Vec3d::UnitX(), Vec3d::UnitZ());
  ClothBody b = makeClothBody(s.x, s.tris, 0.1);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> U(-0.08, 0.08);
  for (Vec3d& x : b.x) x += Vec3d(U(rng), U(rng), U(rng));
  ClothParams p = quietParams();
  p.stretchStiffness = 50;
  p.bendingStiffness = 0.3;
  std::vector<Vec3d> f;
  clothElasticForces(b, p, f);
  const double h = 1e-6;
  double maxErr = 0, maxF = 0;
  for (std::size_t i = 0; i < b.x.size(); ++i)
    for (int k = 0; k < 3; ++k) {
      const double x0 = b.x[i][k];
      b.x[i][k] = x0 + h;
      const ClothEnergy ep = clothEnergy(b, p);
      b.x[i][k] = x0 - h;
      const ClothEnergy em = clothEnergy(b, p);
      b.x[i][k] = x0;
      const double fd = -((ep.membrane + ep.bending) - (em.membrane + em.bending)) / (2 * h);
      maxErr = std::max(maxErr, std::abs(fd - f[i][k]));
      maxF = std::max(maxF, std::abs(f[i][k]));
    }
  EXPECT_GT(maxF, 1.0);
  EXPECT_LT(maxErr, 1e-6 * maxF);
}

TEST(Cloth, FlatSheetHasNoBendingForce) {
  Sheet s = bcsSheet(6, 1.0, Vec3d::Zero(), Vec3d::UnitX(), Vec3d::UnitZ());
  ClothBody b = makeClothBody(s.x, s.tris, 0.1);
  // Stretch and shear it in its plane: membrane forces, but the sheet stays flat.
  for (Vec3d& x : b.x) x = Vec3d(1.3 * x.x() + 0.2 * x.z(), 0.0, 0.9 * x.z());
  ClothParams p = quietParams();
  p.stretchStiffness = 0;
  p.bendingStiffness = 1.0;
  std::vector<Vec3d> f;
  clothElasticForces(b, p, f);
  double maxF = 0;
  for (const Vec3d& v : f) maxF = std::max(maxF, v.norm());
  EXPECT_EQ(clothEnergy(b, p).bending, 0.0);
  EXPECT_LT(maxF, 1e-12);
  // The same sheet, bent: bending forces appear (so the check above is not vacuous).
  b.x[s.centreNode()].y() += 0.05;
  clothElasticForces(b, p, f);
  maxF = 0;
  for (const Vec3d& v : f) maxF = std::max(maxF, v.norm());
  EXPECT_GT(maxF, 1e-2);
}

TEST(Cloth, DihedralAngleOfAKnownFold) {
  const Vec3d e0(0, 0, 0), e1(1, 0, 0), a(0.5, 1, 0);
  for (double deg : {0.0, 30.0, 90.0, 150.0, -60.0}) {
    const double t = deg * std::numbers::pi / 180;
    // b rotated about the edge by t away from the flat position (0.5, -1, 0).
    const Vec3d b(0.5, -std::cos(t), std::sin(t));
    EXPECT_NEAR(std::abs(dihedralAngle(e0, e1, a, b)), std::abs(t), 1e-12) << deg;
  }
}

TEST(Cloth, FoldedSheetUnfolds) {
  // A 1 m strip folded by 90 degrees along its middle line, flat at rest, no gravity.
  Sheet s = bcsSheet(8, 1.0, Vec3d::Zero(), Vec3d::UnitX(), Vec3d::UnitZ());
  ClothBody b = makeClothBody(s.x, s.tris, 0.1);
  for (Vec3d& x : b.x)
    if (x.x() > 0.5) x = Vec3d(0.5, x.x() - 0.5, x.z());
  ClothParams p = quietParams();
  p.gravity = Vec3d::Zero();
  p.stretchStiffness = 200;
  p.bendingStiffness = 0.05;
  p.massDamping = 1.0;
  auto maxAngle = [&] {
    double m = 0;
    for (const auto& e : b.bendingEdges)
      m = std::max(m, std::abs(dihedralAngle(b.x[e[0]], b.x[e[1]], b.x[e[2]], b.x[e[3]])));
    return m;
  };
  const double angle0 = maxAngle();
  EXPECT_NEAR(angle0, std::numbers::pi / 2, 1e-9);
  const double bend0 = clothEnergy(b, p).bending;
  ClothWorkspace ws;
  for (int step = 0; step < 400; ++step) stepCloth(b, p, {}, 0.01, ws);
  EXPECT_LT(maxAngle(), 0.05 * angle0);
  EXPECT_LT(clothEnergy(b, p).bending, 1e-3 * bend0);
}

// Sag of the centre of a horizontal 1 m sheet hanging from its four corners, after running to rest.
// Each corner is held over the same 1/8 m square at every resolution: a single pinned node would be a
// point load on a membrane, whose displacement grows like log(1 / h) and never converges.
double sagAtRest(int n, double* maxSpeed, double dt = 0.02, int steps = 200, double stiffness = 20) {
  Sheet s = bcsSheet(n, 1.0, Vec3d::Zero(), Vec3d::UnitX(), Vec3d::UnitZ());
  ClothBody b = makeClothBody(s.x, s.tris, 0.1);
  for (std::size_t i = 0; i < b.x.size(); ++i) {
    const double u = std::min(b.x[i].x(), 1 - b.x[i].x()), w = std::min(b.x[i].z(), 1 - b.x[i].z());
    b.pinned[i] = u <= 0.125 + 1e-9 && w <= 0.125 + 1e-9;
  }
  ClothParams p = quietParams();
  p.stretchStiffness = stiffness;
  p.poissonRatio = 0.0;
  p.bendingStiffness = 1e-4;
  p.massDamping = 4.0;
  p.cgTolerance = 1e-7;
  ClothWorkspace ws;
  for (int step = 0; step < steps; ++step) stepCloth(b, p, {}, dt, ws);
  double vmax = 0;
  for (const Vec3d& v : b.v) vmax = std::max(vmax, v.norm());
  *maxSpeed = vmax;
  return -b.x[s.centreNode()].y();
}

TEST(Cloth, CornerPinnedSagConvergesAndComesToRest) {
  double v8, v16, v32;
  const double s8 = sagAtRest(8, &v8), s16 = sagAtRest(16, &v16), s32 = sagAtRest(32, &v32);
  std::printf("sag 8: %.6f  16: %.6f  32: %.6f m; rest speeds %.2e %.2e %.2e m/s\n", s8, s16, s32, v8, v16, v32);
  EXPECT_GT(s8, 0.05);
  // Converges: the change under refinement shrinks (first order or better).
  const double d1 = std::abs(s16 - s8), d2 = std::abs(s32 - s16);
  EXPECT_LT(d2, 0.6 * d1);
  EXPECT_LT(d2, 0.02 * s32);
  for (double v : {v8, v16, v32}) EXPECT_LT(v, 1e-4);
}

TEST(Cloth, StableAtTheFrameStepAndSameRestState) {
  // One step per 1/48 s frame (the engine's max_dt), a 50x stiffer membrane: backward Euler stays
  // stable and comes to the same equilibrium as small steps (at rest f = 0 whatever dt was).
  double vSmall, vLarge;
  const double small = sagAtRest(12, &vSmall, 0.005, 400, 1000);
  const double large = sagAtRest(12, &vLarge, 1.0 / 48, 100, 1000);
  std::printf("stiff sheet sag: dt 0.005 -> %.6f m, dt 1/48 -> %.6f m (speeds %.1e, %.1e)\n", small, large, vSmall, vLarge);
  EXPECT_TRUE(std::isfinite(large));
  EXPECT_NEAR(large, small, 1e-3 * small);
  EXPECT_LT(vLarge, 1e-4);
}

TEST(Cloth, UndampedSwingingSheetDoesNotGainEnergy) {
  // Horizontal sheet held at two adjacent corners swings down under gravity, no damping.
  Sheet s = bcsSheet(10, 0.5, Vec3d::Zero(), Vec3d::UnitX(), Vec3d::UnitZ());
  ClothBody b = makeClothBody(s.x, s.tris, 0.1);
  b.pinned[s.corner(0, 0)] = b.pinned[s.corner(10, 0)] = 1;
  ClothParams p = quietParams();
  p.stretchStiffness = 200;
  p.bendingStiffness = 1e-4;
  p.cgTolerance = 1e-10;
  ClothWorkspace ws;
  const double e0 = clothEnergy(b, p).total();
  double total = 0;
  for (double m : b.mass) total += m;
  const double scale = total * 9.81 * 0.5;  // m g L: the potential energy the swing can release
  double maxGain = -1e300, maxKinetic = 0;
  for (int step = 0; step < 150; ++step) {
    stepCloth(b, p, {}, 0.005, ws);
    const ClothEnergy e = clothEnergy(b, p);
    maxGain = std::max(maxGain, e.total() - e0);
    maxKinetic = std::max(maxKinetic, e.kinetic);
  }
  EXPECT_GT(maxKinetic, 0.1 * scale);  // it really swings
  EXPECT_LT(maxGain, 1e-3 * scale);
}

// The backward Euler solve's multilevel preconditioner (block Jacobi plus two aggregation coarse
// spaces, cloth.cpp), step after step as a stiff sheet falls and swings from two pinned corners: 64
// iterations to 1e-6 at most, where block Jacobi alone needs 165 and the coarsest space alone 91
// (measured with the other terms disabled).
TEST(Cloth, MultilevelSolveConvergesInFewIterations) {
  Sheet s = bcsSheet(40, 1.0, Vec3d::Zero(), Vec3d::UnitX(), Vec3d::UnitZ());
  ClothBody b = makeClothBody(s.x, s.tris, 0.2);
  pinVerticesNear(b, s.x[s.corner(0, 0)], 1e-9);
  pinVerticesNear(b, s.x[s.corner(40, 0)], 1e-9);
  ClothParams p = quietParams();
  p.stretchStiffness = 500;
  p.bendingStiffness = 2e-5;
  p.cgTolerance = 1e-6;
  p.cgMaxIterations = 400;
  ClothWorkspace ws;
  int worst = 0;
  for (int step = 0; step < 20; ++step) {
    const ClothStepStats st = stepCloth(b, p, {}, 1.0 / 240, ws);
    EXPECT_LE(st.cgResidual, 1e-6) << "step " << step;
    worst = std::max(worst, st.cgIterations);
  }
  std::printf("multilevel CG on a 6400-triangle sheet: at most %d iterations to 1e-6\n", worst);
  EXPECT_LT(worst, 90);
}

TEST(Cloth, ShellMeshMapsIntoTheWorld) {
  const BcsLattice lat = bcsLatticeAround(Vec2d(-0.3, -0.2), Vec2d(0.3, 0.2), 0.05, 1, 1);
  const TriMesh mesh = buildTriMesh(lat, [](const Vec2d& q) {
    const Vec2d d = q.cwiseAbs() - Vec2d(0.3, 0.2);
    return d.cwiseMax(0.0).norm() + std::min(d.maxCoeff(), 0.0);
  });
  const Vec3d centre(0.1, 1.0, -0.2), u = Vec3d::UnitX(), v = -Vec3d::UnitZ();
  const ClothBody b = makeClothFromShell(mesh, centre, u, v, 0.2);
  ASSERT_EQ(b.x.size(), mesh.nodeCount());
  double area = 0, mass = 0;
  for (double a : b.restArea) area += a;
  for (double m : b.mass) mass += m;
  double area2 = 0;
  for (const auto& t : mesh.tris) {
    const Vec2f a = mesh.nodeMaterial[t[0]], c = mesh.nodeMaterial[t[1]], d = mesh.nodeMaterial[t[2]];
    area2 += 0.5 * std::abs(double((c - a).x() * (d - a).y() - (c - a).y() * (d - a).x()));
  }
  EXPECT_NEAR(area, area2, 1e-6 * area2);
  EXPECT_NEAR(mass, 0.2 * area, 1e-12);
  for (const Vec3d& x : b.x) EXPECT_NEAR(x.y(), 1.0, 1e-12);
  // A red-green mesh has green triangles too: every interior edge still bends, rest angle 0.
  for (double t0 : b.bendRestAngle) EXPECT_NEAR(t0, 0.0, 1e-9);
  ClothParams p;
  p.collision.selfCollision = false;
  std::vector<Vec3d> f;
  clothElasticForces(b, p, f);
  for (const Vec3d& fi : f) EXPECT_LT(fi.norm(), 1e-9);
}

}  // namespace
}  // namespace mb
