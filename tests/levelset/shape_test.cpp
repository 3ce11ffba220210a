// Checks of coversACellCentre, the scene validation's "does this shape reach the grid" test: it agrees with
// a scan of every cell centre on random primitives and CSG trees (tiny shapes between centres included) and
// on a sampled distance grid whose trilinear reading overestimates the distance, and it answers on grids of
// billions of cells, which a scan cannot.
#include "engine/levelset/shape.h"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <random>

namespace mb {
namespace {

bool scanCovers(const ShapeDef& s, const GridShape& g) {
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i)
        if (signedDistance(s, g.cellCenter(i, j, k)) <= 0.0) return true;
  return false;
}

// A random primitive around the unit cube, from a tenth of a cell to larger than the grid.
ShapeDef randomPrimitive(std::mt19937& rng, double dx) {
  std::uniform_real_distribution<double> u(-0.3, 1.3), size(-1.0, 0.5);
  ShapeDef s;
  s.kind = static_cast<ShapeKind>(std::uniform_int_distribution<int>(0, 4)(rng));
  s.center = Vec3d(u(rng), u(rng), u(rng));
  const double r = std::pow(10.0, size(rng));  // 0.1 to 3.2
  s.radius = r * (rng() % 3 == 0 ? dx : 1.0) * 0.3;
  s.minorRadius = 0.3 * s.radius;
  s.halfHeight = 0.5 * s.radius;
  s.halfExtents = s.radius * Vec3d(1.0, 0.4, 0.7);
  s.axis = Vec3d(u(rng), u(rng), u(rng)).normalized();
  return s;
}

ShapeDef randomShape(std::mt19937& rng, double dx, int depth) {
  if (depth == 0 || rng() % 3 == 0) return randomPrimitive(rng, dx);
  ShapeDef s;
  s.kind = static_cast<ShapeKind>(5 + rng() % 3);  // union, intersection, difference
  const int n = 2 + rng() % 2;
  for (int c = 0; c < n; ++c) s.children.push_back(randomShape(rng, dx, depth - 1));
  return s;
}

TEST(CoversACellCentre, AgreesWithAScanOfEveryCentreOnRandomShapesAndCsg) {
  std::mt19937 rng(7);
  GridShape g;
  g.nx = 20;
  g.ny = 13;
  g.nz = 17;
  g.dx = 1.0 / 20;
  g.origin = Vec3d(0.003, -0.011, 0.007);
  int covered = 0, missed = 0;
  for (int t = 0; t < 3000; ++t) {
    const ShapeDef s = randomShape(rng, g.dx, 2);
    const bool want = scanCovers(s, g);
    ASSERT_EQ(coversACellCentre(s, g), want) << "shape " << t << " (" << shapeKindName(s.kind) << ")";
    (want ? covered : missed) += 1;
  }
  // Both answers are exercised, including shapes that reach the grid and cover no centre.
  EXPECT_GT(covered, 500);
  EXPECT_GT(missed, 500);
}

TEST(CoversACellCentre, ASphereSmallerThanACellIsFoundOnlyWhereItHoldsACentre) {
  GridShape g;
  g.nx = g.ny = g.nz = 40;
  g.dx = 0.025;
  ShapeDef s;
  s.radius = 0.1 * g.dx;
  s.center = g.cellCenter(31, 7, 22) + Vec3d(0.05, -0.03, 0.02) * g.dx;
  EXPECT_TRUE(coversACellCentre(s, g));
  s.center = g.node(31, 7, 22);  // a corner: every centre is 0.87 dx away
  EXPECT_FALSE(coversACellCentre(s, g));
}

// A "mesh" whose distance grid samples the distance to a point on coarse voxels, less a radius of a third
// of a voxel: read trilinearly it climbs up to sqrt(3) times faster than the distance along a voxel's
// diagonal, so a block's middle can read farther outside than the block's half diagonal while a corner
// centre is inside. The skipping must allow for that (it does not without the mesh's sqrt(3) voxels).
TEST(CoversACellCentre, ASampledDistanceThatOverestimatesStillFindsItsCentres) {
  auto mesh = std::make_shared<ShapeMesh>();
  mesh->voxelSize = 0.1;
  mesh->band = 3;
  mesh->grid.nx = mesh->grid.ny = mesh->grid.nz = 9;
  mesh->grid.dx = mesh->voxelSize;
  mesh->grid.origin = Vec3d::Constant(-0.45);  // a sample at the origin
  mesh->phi.resize(9, 9, 9);
  const double R = 0.035;
  for (int k = 0; k < 9; ++k)
    for (int j = 0; j < 9; ++j)
      for (int i = 0; i < 9; ++i) mesh->phi(i, j, k) = float(mesh->grid.cellCenter(i, j, k).norm() - R);
  mesh->lo = Vec3d::Constant(-0.3);  // bounds of the vertices: the inside and more
  mesh->hi = Vec3d::Constant(0.3);
  ShapeDef s;
  s.kind = ShapeKind::Mesh;
  s.mesh = mesh;
  GridShape g;
  g.nx = g.ny = g.nz = 48;
  g.dx = 0.01;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-0.05, 0.53);
  int covered = 0;
  for (int t = 0; t < 700; ++t) {
    s.center = Vec3d(u(rng), u(rng), u(rng));
    const bool want = scanCovers(s, g);
    ASSERT_EQ(coversACellCentre(s, g), want) << "centre " << s.center.transpose();
    covered += want;
  }
  EXPECT_GT(covered, 70);
}

// A 5 m long domain of 82M cells whose cylinder grazes it without covering a centre took a scan of 45M
// distances (found by the scene fuzzer); grids of billions of cells are answered the same way.
TEST(CoversACellCentre, AnswersOnGridsTooLargeToScan) {
  GridShape g;
  g.nx = 254;
  g.ny = 1278;
  g.nz = 254;
  g.dx = 5.0 / 1278;
  ShapeDef c;
  c.kind = ShapeKind::Cylinder;
  c.axis = Vec3d::UnitY();
  c.center = Vec3d(0.5 * g.nx * g.dx, 2.5, -0.3 + 0.4 * g.dx);  // reaches z = 0.4 dx < the first centre
  c.radius = 0.3;
  c.halfHeight = 3.0;
  EXPECT_FALSE(coversACellCentre(c, g));
  c.center.z() += 0.2 * g.dx;  // now past the first row of centres
  EXPECT_TRUE(coversACellCentre(c, g));

  GridShape huge;
  huge.nx = huge.ny = huge.nz = 2000;  // 8e9 cells
  huge.dx = 1e-3;
  ShapeDef dot;
  dot.radius = 0.1 * huge.dx;
  dot.center = huge.cellCenter(1999, 1999, 1999);
  EXPECT_TRUE(coversACellCentre(dot, huge));
  dot.center = huge.node(1999, 1999, 1999);
  EXPECT_FALSE(coversACellCentre(dot, huge));
  ShapeDef far = dot;
  far.center = Vec3d::Constant(1e300);  // the index would overflow an int
  far.radius = 1e299;
  EXPECT_FALSE(coversACellCentre(far, huge));
  ShapeDef half;
  half.kind = ShapeKind::Plane;
  half.axis = Vec3d(1, 1, 1).normalized();
  half.center = Vec3d::Constant(-1e-4);
  EXPECT_FALSE(coversACellCentre(half, huge));
  half.center = huge.cellCenter(0, 0, 0);
  EXPECT_TRUE(coversACellCentre(half, huge));
}

}  // namespace
}  // namespace mb
