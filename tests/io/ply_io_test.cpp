#include "engine/io/ply_io.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include "engine/io/atomic_file.h"
#include "tests/support/file_size_limit.h"

namespace fs = std::filesystem;

namespace {

fs::path freshDir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("mb_ply_" + std::to_string(::getpid()) + "_" + name);
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

}  // namespace

TEST(PlyIo, MeshWithPropertiesRoundTrips) {
  const fs::path d = freshDir("mesh");
  // A tetrahedron's surface with per-vertex temperature and reaction coordinate.
  const std::vector<mb::Vec3f> verts = {{0, 0, 0}, {1.5f, 0, 0}, {0, 2.25f, 0}, {0, 0, -3.125f}};
  const std::vector<std::array<int, 3>> faces = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  const std::vector<float> temperature = {300.0f, 310.5f, 1200.25f, 1e-7f};
  const std::vector<float> reaction = {0.0f, 0.5f, 1.0f, -0.0f};
  mb::writePly(d / "solid.0001.ply", verts, faces, {{"temperature", &temperature}, {"reaction", &reaction}});

  const std::string bytes = mb::readFile(d / "solid.0001.ply");
  EXPECT_EQ(bytes.rfind("ply\nformat binary_little_endian 1.0\n", 0), 0u);
  EXPECT_NE(bytes.find("property list uchar int vertex_indices"), std::string::npos);

  const mb::PlyMesh m = mb::readPly(d / "solid.0001.ply");
  ASSERT_EQ(m.vertices.size(), verts.size());
  for (std::size_t i = 0; i < verts.size(); ++i) EXPECT_EQ(m.vertices[i], verts[i]) << i;
  EXPECT_EQ(m.faces, faces);
  ASSERT_EQ(m.vertexProps.size(), 2u);
  EXPECT_EQ(m.vertexProps[0].first, "temperature");
  EXPECT_EQ(m.vertexProps[0].second, temperature);
  EXPECT_EQ(m.vertexProps[1].first, "reaction");
  EXPECT_EQ(m.vertexProps[1].second, reaction);
  EXPECT_TRUE(std::signbit(m.vertexProps[1].second[3]));  // bit-exact, not only equal
  // Header + 4 vertices * 5 floats + 4 faces * (1 + 12) bytes: nothing more, nothing less.
  const std::size_t headerEnd = bytes.find("end_header\n") + 11;
  EXPECT_EQ(bytes.size() - headerEnd, 4u * 20u + 4u * 13u);
  fs::remove_all(d);
}

TEST(PlyIo, PointSetsHaveNoFaceElement) {
  const fs::path d = freshDir("points");
  std::vector<mb::Vec3f> pts;
  std::vector<float> vx;
  for (int i = 0; i < 1000; ++i) {
    pts.emplace_back(0.001f * i, -0.5f * i, 3.0f);
    vx.push_back(float(i) * 0.25f);
  }
  mb::writePly(d / "particles.0001.ply", pts, {}, {{"vx", &vx}});
  EXPECT_EQ(mb::readFile(d / "particles.0001.ply").find("element face"), std::string::npos);
  const mb::PlyMesh m = mb::readPly(d / "particles.0001.ply");
  EXPECT_EQ(m.vertices, pts);
  EXPECT_TRUE(m.faces.empty());
  ASSERT_EQ(m.vertexProps.size(), 1u);
  EXPECT_EQ(m.vertexProps[0].second, vx);
  fs::remove_all(d);
}

TEST(PlyIo, BadInputThrowsAndTruncationIsDetected) {
  const fs::path d = freshDir("bad");
  const std::vector<mb::Vec3f> verts = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  const std::vector<float> shortProp = {1.0f};
  EXPECT_THROW(mb::writePly(d / "a.ply", verts, {{0, 1, 3}}), mb::IoError);
  EXPECT_THROW(mb::writePly(d / "b.ply", verts, {{0, 1, 2}}, {{"temperature", &shortProp}}), mb::IoError);
  EXPECT_THROW(mb::writePly(d / "c.ply", verts, {{0, 1, 2}}, {{"x", &shortProp}}), mb::IoError);
  EXPECT_TRUE(fs::is_empty(d));
  mb::writePly(d / "ok.ply", verts, {{0, 1, 2}});
  const std::string bytes = mb::readFile(d / "ok.ply");
  mb::writeFileAtomic(d / "cut.ply", bytes.substr(0, bytes.size() - 5));
  EXPECT_THROW(mb::readPly(d / "cut.ply"), mb::IoError);
  EXPECT_THROW(mb::readPly(d / "missing.ply"), mb::IoError);
  fs::remove_all(d);
}

// A surface that does not fit under the file-size limit (EFBIG, as a full disk): IoError naming the file,
// nothing left behind in the folder.
TEST(PlyIo, AWritePastTheFileSizeLimitFailsNamingTheFile) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  const fs::path d = freshDir("efbig");
  std::vector<mb::Vec3f> points(20'000);
  std::vector<float> t(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) {
    points[i] = mb::Vec3f(float(i), 0.5f * float(i), 0.25f);
    t[i] = float(i);
  }
  EXPECT_EXIT(
      {
        mb::test::limitFileSize(8192);
        std::string message = "no IoError";
        bool clean = false;
        try {
          mb::writePly(d / "torus.0007.ply", points, {}, {{"temperature", &t}});
        } catch (const mb::IoError& e) {
          message = e.what();
          clean = fs::is_empty(d);
        }
        fs::remove_all(d);
        mb::test::finishChild(clean, message + (clean ? " [nothing left]" : " [files left behind]"));
      },
      ::testing::ExitedWithCode(0), "torus\\.0007\\.ply: write failed: File too large \\[nothing left\\]");
  fs::remove_all(d);
}
