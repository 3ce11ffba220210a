#include "engine/render/surface_scene.h"

#include <gtest/gtest.h>
#include <tbb/parallel_for.h>

#include <cmath>

namespace {

using mb::Vec3d;
using mb::Vec3f;

TEST(SurfaceScene, HitsTheNearestTriangleAndInterpolatesItsVertices) {
  mb::SurfaceScene s;
  // Two unit squares facing +z at z = 0 and z = -1; the near one carries temperature and reaction.
  const std::vector<Vec3f> near = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}};
  const std::vector<Vec3f> far = {{0, 0, -1}, {1, 0, -1}, {1, 1, -1}, {0, 1, -1}};
  const std::vector<std::array<int, 3>> quad = {{0, 1, 2}, {0, 2, 3}};
  s.addMesh(far, quad, {}, {});
  s.addMesh(near, quad, {300, 500, 500, 300}, {0, 1, 1, 0});
  s.commit();
  mb::SurfaceHit h;
  ASSERT_TRUE(s.intersect(Vec3d(0.25, 0.5, 2), Vec3d(0, 0, -1), 1e30, h));
  EXPECT_NEAR(h.t, 2.0, 1e-6);
  EXPECT_EQ(h.mesh, 1);
  EXPECT_FALSE(h.sphere);
  ASSERT_TRUE(h.hasTemperature && h.hasReaction);
  EXPECT_NEAR(h.temperature, 350.0, 1e-3);  // a quarter of the way from x = 0 to x = 1
  EXPECT_NEAR(h.reaction, 0.25, 1e-6);
  EXPECT_NEAR(h.normal.z(), 1.0, 1e-6);     // facing the ray
  // From behind: the far square, normal turned toward the ray; tMax cuts it off.
  ASSERT_TRUE(s.intersect(Vec3d(0.5, 0.5, -3), Vec3d(0, 0, 1), 1e30, h));
  EXPECT_NEAR(h.t, 2.0, 1e-6);
  EXPECT_EQ(h.mesh, 0);
  EXPECT_FALSE(h.hasTemperature);
  EXPECT_NEAR(h.normal.z(), -1.0, 1e-6);
  EXPECT_FALSE(s.intersect(Vec3d(0.5, 0.5, -3), Vec3d(0, 0, 1), 1.5, h));
  EXPECT_FALSE(s.intersect(Vec3d(2, 2, 2), Vec3d(0, 0, -1), 1e30, h));
}

TEST(SurfaceScene, SpheresAndThreadSafety) {
  mb::SurfaceScene s;
  s.addSpheres({{0, 0, 0}, {3, 0, 0}}, {0.5f, 0.25f});
  s.commit();
  std::vector<double> t(1000, -1);
  tbb::parallel_for(0, 1000, [&](int i) {
    mb::SurfaceHit h;
    const Vec3d o(i % 2 ? 3.0 : 0.0, 0, 5);
    if (s.intersect(o, Vec3d(0, 0, -1), 1e30, h) && h.sphere) t[i] = h.t;
  });
  for (int i = 0; i < 1000; ++i) EXPECT_NEAR(t[i], i % 2 ? 4.75 : 4.5, 1e-5) << i;
  EXPECT_THROW(s.addSpheres({{0, 0, 0}, {1, 1, 1}}, {0.1f, 0.2f, 0.3f}), std::invalid_argument);
}

}  // namespace
