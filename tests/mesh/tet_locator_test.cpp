// Point location in the red-green meshes (engine/mesh/tet_locator.h): a point inside the mesh gets an
// element containing it; a point just outside, the least-outside element, whose weights still reproduce
// the point (the affine extension that carries embedded points a little beyond the kept elements).
#include <gtest/gtest.h>

#include <random>

#include "engine/levelset/shape.h"
#include "engine/mesh/tet_locator.h"
#include "engine/mesh/tet_mesh.h"

namespace mb {
namespace {

TEST(TetLocator, FindsTheContainingElementAndExtendsItJustOutside) {
  ShapeDef s;
  s.kind = ShapeKind::Torus;
  s.center = Vec3d::Constant(0.5);
  s.radius = 0.25;
  s.minorRadius = 0.08;
  const BccLattice lat = bccLatticeAround(Vec3d::Constant(0.17), Vec3d::Constant(0.83), 0.04, 2);
  const TetMesh mesh = buildTetMesh(lat, [&](const Vec3d& p) { return signedDistance(s, p); });
  TetLocator loc;
  loc.build(mesh, lat.unitsPerCell());
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0, 1);
  int inside = 0, outside = 0;
  for (int trial = 0; trial < 4000; ++trial) {
    // A random point of a random element (inside), or pushed out of the solid by up to 2 lattice units.
    const auto& t = mesh.tets[std::size_t(trial * 7919) % mesh.tetCount()];
    double w[4] = {u(rng), u(rng), u(rng), u(rng)};
    const double sum = w[0] + w[1] + w[2] + w[3];
    Vec3d q = Vec3d::Zero();
    for (int a = 0; a < 4; ++a) q += w[a] / sum * mesh.nodeLattice[t[a]].cast<double>();
    const bool out = trial % 2 == 1;
    if (out) q += Vec3d(u(rng) - 0.5, u(rng) - 0.5, u(rng) - 0.5).normalized() * 2.0;
    const TetLocator::Hit h = loc.locate(q);
    ASSERT_GE(h.element, 0) << "trial " << trial;
    const auto& e = mesh.tets[std::size_t(h.element)];
    Vec3d back = Vec3d::Zero();
    double wsum = 0, wmin = 1;
    for (int a = 0; a < 4; ++a) {
      back += h.weights[a] * mesh.nodeLattice[e[a]].cast<double>();
      wsum += h.weights[a];
      wmin = std::min(wmin, h.weights[a]);
    }
    EXPECT_NEAR((back - q).norm(), 0.0, 1e-9) << "trial " << trial;
    EXPECT_NEAR(wsum, 1.0, 1e-12);
    if (!out) {
      EXPECT_GE(wmin, -1e-9) << "a point of an element is located in an element that contains it";
      ++inside;
    } else {
      ++outside;
    }
  }
  EXPECT_EQ(inside + outside, 4000);
}

}  // namespace
}  // namespace mb
