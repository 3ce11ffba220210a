#include "engine/io/vdb_io.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>

#include "engine/io/atomic_file.h"
#include "tests/support/file_size_limit.h"

namespace fs = std::filesystem;

namespace {

fs::path freshDir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("mb_vdb_" + std::to_string(::getpid()) + "_" + name);
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

/// A 20x16x12 grid whose origin and spacing are not round numbers in index space.
mb::GridShape testShape() {
  mb::GridShape s;
  s.nx = 20; s.ny = 16; s.nz = 12;
  s.dx = 0.05;
  s.origin = mb::Vec3d(-1.0, 0.5, 2.0);
  return s;
}

struct Fields {
  mb::Array3f density, surface, u, v, w;
};

constexpr float kTol = 1e-3f;

Fields makeFields(const mb::GridShape& s) {
  Fields f;
  f.density.resize(s.nx, s.ny, s.nz);
  f.surface.resize(s.nx, s.ny, s.nz);
  const mb::Vec3d c = s.origin + s.size() * 0.5;
  for (int k = 0; k < s.nz; ++k)
    for (int j = 0; j < s.ny; ++j)
      for (int i = 0; i < s.nx; ++i) {
        const mb::Vec3d p = s.cellCenter(i, j, k);
        const double r = (p - c).norm();
        // A smoke puff: zero outside r = 0.3, a few cells with values just under the tolerance.
        float rho = float(std::max(0.0, 1.0 - r / 0.3));
        if (rho > 0 && rho < 0.02f) rho = 0.5f * kTol;
        f.density(i, j, k) = rho;
        // A sphere of radius 0.2 (world units), signed distance, negative inside.
        f.surface(i, j, k) = float(r - 0.2);
      }
  f.u.resize(s.nx + 1, s.ny, s.nz);
  f.v.resize(s.nx, s.ny + 1, s.nz);
  f.w.resize(s.nx, s.ny, s.nz + 1);
  // A swirl in the lower half in z, nothing above: the upper voxels stay inactive.
  for (int k = 0; k < s.nz; ++k)
    for (int j = 0; j <= s.ny; ++j)
      for (int i = 0; i <= s.nx; ++i) {
        if (k >= s.nz / 2) continue;
        if (j < s.ny) f.u(i, j, k) = 0.1f * float(j) - 0.7f;
        if (i < s.nx) f.v(i, j, k) = -0.2f * float(i) + 1.3f;
      }
  for (int k = 0; k <= s.nz / 2; ++k)
    for (int j = 0; j < s.ny; ++j)
      for (int i = 0; i < s.nx; ++i) f.w(i, j, k) = 0.01f * float(i + j);
  return f;
}

}  // namespace

TEST(VdbIo, FrameRoundTripsGridsTransformAndClasses) {
  const fs::path d = freshDir("frame");
  const mb::GridShape s = testShape();
  const float band = float(3 * s.dx);
  const Fields f = makeFields(s);
  const fs::path file = d / "fluid.0001.vdb";
  mb::writeVdbFrame(file, s,
                    {{"density", &f.density, false, 0.0f, kTol}, {"surface", &f.surface, true, band, 0.0f}},
                    {{"vel", &f.u, &f.v, &f.w, 0.0f}}, {{"time", 0.25}, {"frame", 1}});

  // Grid names, classes, transform, metadata.
  const mb::VdbFileInfo info = mb::readVdbInfo(file);
  ASSERT_EQ(info.grids.size(), 3u);
  EXPECT_EQ(info.meta.at("time"), 0.25);
  EXPECT_EQ(info.meta.at("frame"), 1.0);
  std::map<std::string, mb::VdbGridInfo> byName;
  for (const auto& g : info.grids) byName[g.name] = g;
  ASSERT_TRUE(byName.count("density") && byName.count("surface") && byName.count("vel"));
  EXPECT_EQ(byName["density"].gridClass, "fog volume");
  EXPECT_EQ(byName["density"].valueType, "float");
  EXPECT_EQ(byName["surface"].gridClass, "level set");
  EXPECT_FLOAT_EQ(float(byName["surface"].background), band);
  EXPECT_EQ(byName["vel"].gridClass, "staggered");
  EXPECT_EQ(byName["vel"].valueType, "vec3s");
  EXPECT_EQ(byName["vel"].vectorType, "contravariant relative");
  for (const auto& [name, g] : byName) {
    EXPECT_TRUE(g.linearTransform && g.uniformScale) << name;
    EXPECT_NEAR(g.voxelSize, s.dx, 1e-15) << name;
    EXPECT_NEAR((g.voxel0World - s.cellCenter(0, 0, 0)).norm(), 0.0, 1e-12) << name;
  }

  // Scalars: active exactly where the value leaves the background's tolerance (fog) or the band
  // (level set); active values bit-exact; inactive ones at the background (+-band for the level set).
  const auto scalars = mb::readVdbScalars(file, s);
  ASSERT_EQ(scalars.size(), 2u);
  std::size_t fogActive = 0, fogInactiveNonZero = 0, lsActive = 0, lsInsideInactive = 0;
  for (const auto& g : scalars) {
    EXPECT_EQ(g.activeOutside, 0u) << g.name;
    for (int k = 0; k < s.nz; ++k)
      for (int j = 0; j < s.ny; ++j)
        for (int i = 0; i < s.nx; ++i) {
          const bool on = g.active(i, j, k) != 0;
          const float got = g.data(i, j, k);
          if (g.name == "density") {
            const float want = f.density(i, j, k);
            EXPECT_FALSE(g.levelSet);
            ASSERT_EQ(on, std::fabs(want) > kTol) << i << " " << j << " " << k;
            if (on) { ASSERT_EQ(got, want); ++fogActive; }
            else { ASSERT_EQ(got, 0.0f); if (want != 0) ++fogInactiveNonZero; }
          } else {
            const float phi = f.surface(i, j, k);
            EXPECT_TRUE(g.levelSet);
            ASSERT_EQ(on, std::fabs(phi) < band) << i << " " << j << " " << k;
            if (on) { ASSERT_EQ(got, phi); ++lsActive; }
            else {
              ASSERT_EQ(got, std::copysign(band, phi)) << i << " " << j << " " << k;
              if (phi < 0) ++lsInsideInactive;
            }
          }
        }
  }
  EXPECT_GT(fogActive, 100u);
  EXPECT_GT(fogInactiveNonZero, 0u);  // the cells under the tolerance really were there
  EXPECT_GT(lsActive, 100u);
  EXPECT_GT(lsInsideInactive, 0u);    // the sphere's deep inside is inactive and negative
  EXPECT_EQ(byName["density"].activeVoxels, fogActive);
  EXPECT_EQ(byName["surface"].activeVoxels, lsActive);

  // The staggered velocity: voxel (i,j,k) = (u, v, w) on the lower faces of cell (i,j,k).
  const auto vecs = mb::readVdbVectors(file, s);
  ASSERT_EQ(vecs.size(), 1u);
  const auto& vel = vecs[0];
  EXPECT_EQ(vel.name, "vel");
  EXPECT_TRUE(vel.staggered);
  for (int k = 0; k < s.nz; ++k)
    for (int j = 0; j < s.ny; ++j)
      for (int i = 0; i <= s.nx; ++i) ASSERT_EQ(vel.u(i, j, k), f.u(i, j, k));
  for (int k = 0; k < s.nz; ++k)
    for (int j = 0; j <= s.ny; ++j)
      for (int i = 0; i < s.nx; ++i) ASSERT_EQ(vel.v(i, j, k), f.v(i, j, k));
  for (int k = 0; k <= s.nz; ++k)
    for (int j = 0; j < s.ny; ++j)
      for (int i = 0; i < s.nx; ++i) ASSERT_EQ(vel.w(i, j, k), f.w(i, j, k));
  std::size_t velActive = 0;
  for (int k = 0; k <= s.nz; ++k)
    for (int j = 0; j <= s.ny; ++j)
      for (int i = 0; i <= s.nx; ++i) {
        const float cu = (j < s.ny && k < s.nz) ? f.u(i, j, k) : 0.0f;
        const float cv = (i < s.nx && k < s.nz) ? f.v(i, j, k) : 0.0f;
        const float cw = (i < s.nx && j < s.ny) ? f.w(i, j, k) : 0.0f;
        const bool want = cu != 0 || cv != 0 || cw != 0;
        ASSERT_EQ(vel.active(i, j, k) != 0, want) << i << " " << j << " " << k;
        velActive += want;
      }
  EXPECT_EQ(byName["vel"].activeVoxels, velActive);
  EXPECT_LT(velActive, std::size_t(s.nx + 1) * (s.ny + 1) * (s.nz + 1));  // the still region is skipped
  fs::remove_all(d);
}

TEST(VdbIo, BadViewsThrowAndLeaveNoFile) {
  const fs::path d = freshDir("bad");
  const mb::GridShape s = testShape();
  mb::Array3f wrong;
  wrong.resize(s.nx, s.ny, s.nz + 1);
  EXPECT_THROW(mb::writeVdbFrame(d / "a.vdb", s, {{"density", &wrong}}, {}), mb::IoError);
  mb::Array3f ok;
  ok.resize(s.nx, s.ny, s.nz);
  EXPECT_THROW(mb::writeVdbFrame(d / "b.vdb", s, {{"surface", &ok, true, 0.0f}}, {}), mb::IoError);  // no band
  EXPECT_THROW(mb::writeVdbFrame(d / "c.vdb", s, {}, {{"vel", &ok, &ok, &ok}}), mb::IoError);
  EXPECT_TRUE(fs::is_empty(d));
  EXPECT_THROW(mb::readVdbInfo(d / "missing.vdb"), mb::IoError);
  mb::writeFileAtomic(d / "garbage.vdb", std::string(1000, 'g'));
  try {
    mb::readVdbScalars(d / "garbage.vdb", s);
    FAIL() << "no IoError";
  } catch (const mb::IoError& e) {
    EXPECT_NE(std::string(e.what()).find("garbage.vdb"), std::string::npos) << e.what();
  }
  fs::remove_all(d);
}

// A frame that does not fit under the file-size limit (EFBIG, as a full disk): IoError naming the frame
// and the cause, the frame written before under that name intact, no temporary left. OpenVDB's own
// File::write ignores its stream's state, so this used to rename a truncated file into place.
TEST(VdbIo, AWritePastTheFileSizeLimitFailsNamingTheFileAndKeepsTheOldFrame) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  const fs::path d = freshDir("efbig");
  const mb::GridShape s = testShape();
  const Fields f = makeFields(s);
  const fs::path p = d / "fluid.0004.vdb";
  mb::writeVdbFrame(p, s, {{"density", &f.density, false, 0.0f, kTol}}, {});
  const std::string old = mb::readFile(p);
  const std::vector<mb::VdbScalarView> scalars = {{"density", &f.density, false, 0.0f, kTol},
                                                  {"surface", &f.surface, true, 0.15f, 0.0f}};
  const std::vector<mb::VdbVectorView> vectors = {{"vel", &f.u, &f.v, &f.w, 0.0f}};
  mb::writeVdbFrame(d / "full.vdb", s, scalars, vectors);
  const std::uintmax_t full = fs::file_size(d / "full.vdb");
  fs::remove(d / "full.vdb");
  ASSERT_GT(full, old.size() + 2048);
  EXPECT_EXIT(
      {
        mb::test::limitFileSize(rlim_t(old.size() + 1024));  // the old frame would fit, the new one does not
        std::string message = "no IoError";
        bool kept = false;
        try {
          mb::writeVdbFrame(p, s, scalars, vectors);
        } catch (const mb::IoError& e) {
          message = e.what();
          std::size_t entries = 0;
          for (const auto& entry : fs::directory_iterator(d)) entries += entry.path() == p ? 1 : 100;
          kept = entries == 1 && mb::readFile(p) == old;
        }
        fs::remove_all(d);
        mb::test::finishChild(kept, message + (kept ? " [old frame kept, no temporary]" : " [old frame or temporary wrong]"));
      },
      ::testing::ExitedWithCode(0), "fluid\\.0004\\.vdb: write .* failed: File too large \\[old frame kept, no temporary\\]");
  fs::remove_all(d);
}
