#include "engine/io/vdb_render.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>

#include "engine/io/vdb_io.h"
#include "tests/support/grid_fill.h"

namespace fs = std::filesystem;
using mb::Vec3d;

namespace {

// The test program's scratch directory, removed when it ends.
struct Scratch {
  fs::path dir = fs::temp_directory_path() / ("mb_vdbrender_" + std::to_string(::getpid()));
  ~Scratch() { fs::remove_all(dir); }
} gScratch;

fs::path tmpFile(const std::string& name) {
  const fs::path& d = gScratch.dir;
  fs::create_directories(d);
  return d / name;
}

mb::GridShape grid(int n, double size, const Vec3d& origin) {
  mb::GridShape g;
  g.nx = g.ny = g.nz = n;
  g.dx = size / n;
  g.origin = origin;
  return g;
}

TEST(VdbRender, RayHitsTheLiquidSurfaceWithinATenthOfACell) {
  const mb::GridShape g = grid(64, 1.0, Vec3d(-0.5, 0.0, 0.25));
  const Vec3d c = g.origin + Vec3d(0.5, 0.5, 0.5);
  const double r = 0.3;
  mb::Array3f phi;
  mb::test::fill(g, phi, [&](const Vec3d& p) { return (p - c).norm() - r; });
  const fs::path f = tmpFile("sphere.vdb");
  mb::writeVdbFrame(f, g, {{"surface", &phi, true, float(3 * g.dx), 0.0f}}, {});
  mb::VdbFrameGrids grids(f);
  ASSERT_TRUE(grids.hasSurface());
  EXPECT_FALSE(grids.hasVolume());
  mb::VdbRayWorker rays(grids);
  for (const Vec3d& dir : {Vec3d(0, 0, -1), Vec3d(1, 1, 1).normalized(), Vec3d(-1, 0.2, 0).normalized()}) {
    const Vec3d o = c - 2.0 * dir;
    double t;
    Vec3d n;
    ASSERT_TRUE(rays.surfaceHit(o, dir, 1e30, t, n));
    EXPECT_NEAR(t, 2.0 - r, 0.1 * g.dx);
    EXPECT_NEAR(n.dot(-dir), 1.0, 1e-2);  // outward, back toward the eye
    EXPECT_FALSE(rays.surfaceHit(o, dir, 1.5, t, n));  // the hit lies beyond tMax
  }
}

TEST(VdbRender, UniformSmokeTransmitsExpMinusSigmaL) {
  // A slab of density 0.2 between z = 0.25 and 0.75 of a 1 m box; a ray along z crosses 0.5 m of it.
  const mb::GridShape g = grid(40, 1.0, Vec3d::Zero());
  mb::Array3f rho;
  mb::test::fill(g, rho, [](const Vec3d& p) { return p.z() > 0.25 && p.z() < 0.75 ? 0.2 : 0.0; });
  const fs::path f = tmpFile("slab.vdb");
  mb::writeVdbFrame(f, g, {{"density", &rho, false, 0.0f, 1e-4f}}, {});
  mb::VdbFrameGrids grids(f);
  ASSERT_TRUE(grids.hasVolume());
  mb::VdbRayWorker rays(grids);
  mb::VolumeLook look;
  look.smokeExtinction = 10.0;
  Vec3d L = Vec3d::Zero();
  double T = 1;
  rays.march(Vec3d(0.5, 0.5, 3), Vec3d(0, 0, -1), 0, 1e30, look, L, T);
  EXPECT_NEAR(T, std::exp(-10.0 * 0.2 * 0.5), 0.02);
  EXPECT_NEAR(L.x(), (1 - T) * look.smokeColor.x(), 1e-9);  // what is not let through is the smoke's colour
  // A ray that misses the smoke, and one stopped before it, are untouched.
  Vec3d L2 = Vec3d::Zero();
  double T2 = 1;
  rays.march(Vec3d(3, 0.5, 0.5), Vec3d(0, 1, 0), 0, 1e30, look, L2, T2);
  rays.march(Vec3d(0.5, 0.5, 3), Vec3d(0, 0, -1), 0, 2.0, look, L2, T2);
  EXPECT_EQ(T2, 1.0);
  EXPECT_EQ(L2, Vec3d::Zero());
}

TEST(VdbRender, HotGasGlowsAndColdGasDoesNot) {
  const mb::GridShape g = grid(32, 1.0, Vec3d::Zero());
  mb::Array3f T;
  mb::test::fill(g, T, [](const Vec3d& p) { return p.x() < 0.5 ? 1800.0 : 400.0; });
  const fs::path f = tmpFile("hot.vdb");
  mb::writeVdbFrame(f, g, {{"temperature", &T, false, 293.15f, 0.5f}}, {});
  mb::VdbFrameGrids grids(f);
  mb::VdbRayWorker rays(grids);
  const mb::VolumeLook look;
  Vec3d hot = Vec3d::Zero(), cold = Vec3d::Zero();
  double th = 1, tc = 1;
  rays.march(Vec3d(0.25, 0.5, 3), Vec3d(0, 0, -1), 0, 1e30, look, hot, th);
  rays.march(Vec3d(0.75, 0.5, 3), Vec3d(0, 0, -1), 0, 1e30, look, cold, tc);
  EXPECT_GT(hot.x(), 1.0);
  EXPECT_GT(hot.x(), hot.y());  // blackbody at 1800 K: red above green above blue
  EXPECT_GT(hot.y(), hot.z());
  EXPECT_EQ(cold, Vec3d::Zero());
  EXPECT_THROW(mb::VdbFrameGrids(tmpFile("missing.vdb")), mb::IoError);
}

TEST(VdbRender, LiquidAgainstTheWallsIsClosedByThem) {
  // Water filling the lower 40% of the box, wall to wall: no zero crossing on the walls, yet a ray
  // from the front below the waterline must stop at the front wall, and one above it at the surface.
  const mb::GridShape g = grid(32, 1.0, Vec3d::Zero());
  mb::Array3f phi;
  mb::test::fill(g, phi, [](const Vec3d& p) { return p.y() - 0.4; });
  const fs::path f = tmpFile("pool.vdb");
  mb::writeVdbFrame(f, g, {{"surface", &phi, true, float(3 * g.dx), 0.0f}}, {});
  mb::VdbFrameGrids grids(f);
  grids.setDomain(g.origin, g.origin + g.size());
  mb::VdbRayWorker rays(grids);
  double t;
  Vec3d n;
  ASSERT_TRUE(rays.surfaceHit(Vec3d(0.5, 0.2, 3), Vec3d(0, 0, -1), 1e30, t, n));
  EXPECT_NEAR(t, 2.0, 1e-9);  // the front wall, z = 1
  EXPECT_EQ(n, Vec3d(0, 0, 1));
  const Vec3d down = Vec3d(0, -1, -1).normalized();
  ASSERT_TRUE(rays.surfaceHit(Vec3d(0.5, 1.4, 1.5), down, 1e30, t, n));  // crosses y = 0.4 at z = 0.5
  EXPECT_NEAR(t, std::sqrt(2.0), 0.1 * g.dx);
  EXPECT_NEAR(n.y(), 1.0, 1e-2);
  EXPECT_FALSE(rays.surfaceHit(Vec3d(0.5, 0.6, 3), Vec3d(0, 0, -1), 1e30, t, n));  // above the water
}

}  // namespace
