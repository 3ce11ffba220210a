// Checks of OBJ reading and mesh -> signed distance (engine/io/mesh_to_levelset.h; kept beside the other
// level-set tests): a generated cube (quads, so the fan split is exercised) and a UV sphere get the right
// signed distance in the band (the cube to 1e-4 dx, the sphere to 0.05 dx) and the clamp beyond it;
// malformed files are refused.
#include "engine/io/mesh_to_levelset.h"
#include "engine/io/vdb_io.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <string>

#include "engine/levelset/shape.h"

namespace mb {
namespace {
namespace fs = std::filesystem;

fs::path tempDir() {
  const fs::path d = fs::temp_directory_path() / ("meltburn_mesh_ls_" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d;
}

// The process's mesh files go when it ends (ctest runs one process per test).
struct RemoveTempFiles : ::testing::Environment {
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(fs::temp_directory_path() / ("meltburn_mesh_ls_" + std::to_string(::getpid())), ec);
  }
};
[[maybe_unused]] ::testing::Environment* const kRemoveTempFiles = ::testing::AddGlobalTestEnvironment(new RemoveTempFiles);

void writeText(const fs::path& p, const std::string& s) {
  std::ofstream f(p, std::ios::binary);
  f << s;
}

/// An axis-aligned box as an OBJ with quad faces (outward winding), comments and v/vt/vn corners.
std::string boxObj(const Vec3d& lo, const Vec3d& hi) {
  std::string s = "# box\no box\n";
  char buf[128];
  for (int c = 0; c < 8; ++c) {
    std::snprintf(buf, sizeof buf, "v %.9g %.9g %.9g\n", (c & 1) ? hi.x() : lo.x(), (c & 2) ? hi.y() : lo.y(),
                  (c & 4) ? hi.z() : lo.z());
    s += buf;
  }
  s += "vt 0 0\nvn 0 0 1\ns off\n";
  // Corner c = x + 2y + 4z, 1-based in the file.
  s += "f 1/1/1 3/1/1 4/1/1 2/1/1\n";      // z = lo
  s += "f 5//1 6//1 8//1 7//1\n";          // z = hi
  s += "f 1 2 6 5\n";                      // y = lo
  s += "f 3 7 8 4\n";                      // y = hi
  s += "f -8 -4 -2 -6\n";                  // x = lo: 1 5 7 3 as negative indices
  s += "f 2 4 8 6\n";                      // x = hi
  return s;
}

TEST(MeshToLevelSet, CubeObjHasTheBoxSignedDistance) {
  const fs::path dir = tempDir();
  const Vec3d lo(0.23, 0.31, 0.27), hi(0.71, 0.66, 0.78);
  writeText(dir / "box.obj", boxObj(lo, hi));
  const TriangleMesh m = readObj(dir / "box.obj");
  ASSERT_EQ(m.vertices.size(), 8u);
  ASSERT_EQ(m.triangles.size(), 12u);

  GridShape g;
  g.nx = 40; g.ny = 36; g.nz = 44;
  g.dx = 0.025;
  g.origin = Vec3d(-0.01, 0.02, 0.0);
  const int band = 3;
  Array3f phi;
  meshToLevelSet(m, g, band, phi);
  ShapeDef box;
  box.kind = ShapeKind::Box;
  box.center = 0.5 * (lo + hi);
  box.halfExtents = 0.5 * (hi - lo);
  double worst = 0;
  int inBand = 0, clampedOk = 0, clampedAll = 0;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double d = signedDistance(box, g.cellCenter(i, j, k));
        const double p = phi(i, j, k);
        if (std::abs(d) < (band - 1) * g.dx) {
          worst = std::max(worst, std::abs(p - d));
          ++inBand;
        } else if (std::abs(d) > (band + 1) * g.dx) {
          ++clampedAll;
          clampedOk += std::abs(std::abs(p) - band * g.dx) < 1e-6 && (p < 0) == (d < 0);
        }
      }
  std::printf("[mesh to level set] cube: %d band cells, max |phi - d| %.2e dx; %d/%d far cells clamped\n", inBand,
              worst / g.dx, clampedOk, clampedAll);
  EXPECT_GT(inBand, 1000);
  // The box is exactly a triangle mesh, so the distance is exact up to float rounding (OpenVDB works in
  // float index space): measured 4.4e-6 dx.
  EXPECT_LT(worst, 1e-4 * g.dx);
  EXPECT_EQ(clampedOk, clampedAll);

  // The round trip through writeObj gives the same triangles.
  writeObj(dir / "box2.obj", m);
  const TriangleMesh m2 = readObj(dir / "box2.obj");
  EXPECT_EQ(m2.triangles, m.triangles);
  EXPECT_EQ(m2.vertices, m.vertices);
  fs::remove_all(dir);
}

TEST(MeshToLevelSet, UvSphereHasTheSphereSignedDistance) {
  const Vec3d c(0.52, 0.47, 0.5);
  const double R = 0.3;
  const int nu = 96, nv = 48;
  TriangleMesh m;
  m.vertices.emplace_back(float(c.x()), float(c.y()), float(c.z() + R));  // north pole
  for (int b = 1; b < nv; ++b)
    for (int a = 0; a < nu; ++a) {
      const double th = std::numbers::pi * b / nv, ph = 2 * std::numbers::pi * a / nu;
      const Vec3d p = c + R * Vec3d(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th));
      m.vertices.emplace_back(float(p.x()), float(p.y()), float(p.z()));
    }
  m.vertices.emplace_back(float(c.x()), float(c.y()), float(c.z() - R));  // south pole
  const int south = int(m.vertices.size()) - 1;
  auto ring = [&](int b, int a) { return 1 + (b - 1) * nu + (a % nu); };
  for (int a = 0; a < nu; ++a) {
    m.triangles.push_back({0, ring(1, a), ring(1, a + 1)});
    m.triangles.push_back({south, ring(nv - 1, a + 1), ring(nv - 1, a)});
  }
  for (int b = 1; b + 1 < nv; ++b)
    for (int a = 0; a < nu; ++a) {
      m.triangles.push_back({ring(b, a), ring(b + 1, a), ring(b + 1, a + 1)});
      m.triangles.push_back({ring(b, a), ring(b + 1, a + 1), ring(b, a + 1)});
    }
  GridShape g;
  g.nx = g.ny = g.nz = 40;
  g.dx = 0.025;
  Array3f phi;
  meshToLevelSet(m, g, 3, phi);
  double worst = 0;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double d = (g.cellCenter(i, j, k) - c).norm() - R;
        if (std::abs(d) < 2 * g.dx) worst = std::max(worst, std::abs(phi(i, j, k) - d));
      }
  // The polygon lies inside the sphere by at most R (1 - cos(pi / 48)) = 0.0006, a fortieth of a cell:
  // the distance to it differs from the sphere's by no more. Measured 0.021 dx.
  std::printf("[mesh to level set] sphere: max |phi - d| %.2e dx\n", worst / g.dx);
  EXPECT_LT(worst, 0.05 * g.dx);
}

TEST(MeshToLevelSet, MalformedObjIsRefusedWithTheLine) {
  const fs::path dir = tempDir();
  writeText(dir / "bad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n");
  try {
    readObj(dir / "bad.obj");
    FAIL() << "an index out of range must throw";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("line 4"), std::string::npos) << e.what();
  }
  writeText(dir / "bad2.obj", "v 0 0 zero\n");
  EXPECT_THROW(readObj(dir / "bad2.obj"), IoError);
  writeText(dir / "bad3.obj", "v 0 0 0\nv 1 0 0\nf 1 2\n");
  EXPECT_THROW(readObj(dir / "bad3.obj"), IoError);
  EXPECT_THROW(readObj(dir / "missing.obj"), IoError);
  fs::remove_all(dir);
}

// OpenVDB's transforms refuse voxels under kVdbMinVoxelSize (1.44e-5 m: a scale whose determinant is under
// 3e-15), throwing its ArithmeticError. The OBJ fuzzer found that escaping meshToLevelSet for a mesh
// 1.2e-12 m across on its 8-cell grid (tests/fuzz/regressions/obj/): such a voxel is now refused up front
// with std::invalid_argument, which the scene loader's voxel_size check never lets through. A voxel at
// the limit works.
TEST(MeshToLevelSet, AVoxelOpenVdbCannotTransformIsRefused) {
  const TriangleMesh tiny = readObj(std::filesystem::path(MELTBURN_SOURCE_DIR) /
                                    "tests/fuzz/regressions/obj/mesh_under_openvdbs_smallest_voxel.obj");
  ASSERT_FALSE(tiny.triangles.empty());
  GridShape g;
  g.nx = g.ny = g.nz = 8;
  g.dx = 1.2e-12 / 8;
  Array3f phi;
  EXPECT_THROW(meshToLevelSet(tiny, g, 2, phi), std::invalid_argument);
  // A 0.1 mm cube at the smallest voxel: its centre is inside.
  const fs::path dir = tempDir();
  writeText(dir / "small.obj", boxObj(Vec3d::Zero(), Vec3d::Constant(1e-4)));
  const TriangleMesh small = readObj(dir / "small.obj");
  g.dx = kVdbMinVoxelSize;
  g.nx = g.ny = g.nz = 12;
  g.origin = Vec3d::Constant(-3 * g.dx);
  ASSERT_NO_THROW(meshToLevelSet(small, g, 2, phi));
  EXPECT_LT(phi(6, 6, 6), 0.0f);
  EXPECT_GT(phi(0, 0, 0), 0.0f);
}

}  // namespace
}  // namespace mb
