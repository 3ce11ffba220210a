#include "engine/render/camera.h"

#include <gtest/gtest.h>

#include "engine/scene/scene_def.h"

namespace {

using mb::Vec3d;

TEST(PinholeCamera, ProjectInvertsTheRayThroughAPixel) {
  const mb::PinholeCamera cam(Vec3d(1, 2, 5), Vec3d(0.3, 0.9, 0.2), 35.0, 640, 360);
  for (const auto& [px, py] : {std::pair{0.5, 0.5}, {320.0, 180.0}, {611.25, 17.5}}) {
    const Vec3d p = cam.position() + 3.7 * cam.direction(px, py);
    double x, y, depth;
    ASSERT_TRUE(cam.project(p, x, y, depth));
    EXPECT_NEAR(x, px, 1e-9);
    EXPECT_NEAR(y, py, 1e-9);
  }
  // Up in the world is up in the picture; behind the camera does not project.
  double x0, y0, x1, y1, d;
  cam.project(Vec3d(0.3, 0.9, 0.2), x0, y0, d);
  cam.project(Vec3d(0.3, 1.9, 0.2), x1, y1, d);
  EXPECT_LT(y1, y0);
  EXPECT_FALSE(cam.project(Vec3d(1, 2, 9), x0, y0, d));
}

TEST(PinholeCamera, DefaultFramesTheWholeDomainFromTheFront) {
  for (const Vec3d size : {Vec3d(1, 2, 1), Vec3d(2, 1, 1), Vec3d(4, 1, 0.5)}) {
    const Vec3d origin(-0.5, 0.25, 1.0);
    const mb::CameraDef c = mb::previewCamera(origin, size, 16.0 / 9.0);
    EXPECT_GT(c.position.z(), origin.z() + size.z());
    const mb::PinholeCamera cam(c, 640, 360);
    for (int n = 0; n < 8; ++n) {
      const Vec3d corner = origin + Vec3d(n & 1 ? size.x() : 0, n & 2 ? size.y() : 0, n & 4 ? size.z() : 0);
      double x, y, d;
      ASSERT_TRUE(cam.project(corner, x, y, d));
      EXPECT_GE(x, 0);
      EXPECT_LE(x, 640);
      EXPECT_GE(y, 0);
      EXPECT_LE(y, 360);
    }
  }
}

TEST(PinholeCamera, LookingStraightDownStillHasAnUp) {
  const mb::PinholeCamera cam(Vec3d(0, 5, 0), Vec3d(0, 0, 0), 40.0, 100, 100);
  const Vec3d d = cam.direction(50, 50);
  EXPECT_NEAR(d.y(), -1.0, 1e-9);
  EXPECT_TRUE(cam.direction(10, 10).allFinite());
}

}  // namespace
