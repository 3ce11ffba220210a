// scripts/blender_import.py in Debian's Blender (issue 14): a small bake of known grids and meshes is
// imported headless, and what Blender reports (grid names, bounding boxes in its Z-up world, mesh
// attributes) is compared with what the files hold; one small image is rendered. Skipped, with a
// message, where blender is not installed (it is a large optional package: not in scripts/setup.sh).
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <unistd.h>

#include <cstdlib>
#include <sstream>

#include "engine/io/atomic_file.h"
#include "engine/io/ply_io.h"
#include "engine/io/png_io.h"
#include "engine/io/vdb_io.h"
#include "engine/scene/scene_json.h"
#include "tests/support/grid_fill.h"

namespace fs = std::filesystem;
using json = nlohmann::json;
using mb::Vec3d;
using mb::Vec3f;

namespace {

bool onPath(const std::string& program) {
  std::stringstream path(std::getenv("PATH") ? std::getenv("PATH") : "");
  std::string dir;
  while (std::getline(path, dir, ':'))
    if (!dir.empty() && ::access((fs::path(dir) / program).c_str(), X_OK) == 0) return true;
  return false;
}

// Our Y-up point as Blender's Z-up one.
Vec3d zUp(const Vec3d& p) { return Vec3d(p.x(), -p.z(), p.y()); }

// The box of a Y-up box [lo, hi] in Blender's frame.
void zUpBox(const Vec3d& lo, const Vec3d& hi, Vec3d& blo, Vec3d& bhi) {
  const Vec3d a = zUp(lo), b = zUp(hi);
  blo = a.cwiseMin(b);
  bhi = a.cwiseMax(b);
}

Vec3d vec(const json& j) { return Vec3d(j[0].get<double>(), j[1].get<double>(), j[2].get<double>()); }

void expectBox(const json& box, const Vec3d& lo, const Vec3d& hi, double tol, const std::string& what) {
  ASSERT_TRUE(box.is_array() && box.size() == 2) << what;
  const Vec3d blo = vec(box[0]), bhi = vec(box[1]);
  for (int d = 0; d < 3; ++d) {
    EXPECT_NEAR(blo[d], lo[d], tol) << what << " min, axis " << d;
    EXPECT_NEAR(bhi[d], hi[d], tol) << what << " max, axis " << d;
  }
}

TEST(BlenderImport, BlenderSeesOurGridsMeshesAndAttributes) {
  if (!onPath("blender")) GTEST_SKIP() << "blender is not installed (apt-get install blender): scripts/blender_import.py not checked";
  const fs::path dir = fs::temp_directory_path() / ("mb_blender_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "frames");

  // A 1 m box of 32 cells, moved off the origin so that a wrong axis or offset shows.
  mb::SceneDef s;
  s.fluid.size = Vec3d(1, 1, 1);
  s.fluid.resolution = 32;
  s.fluid.origin = Vec3d(0.2, 0.0, -0.5);
  mb::writeFileAtomic(dir / "scene.json", mb::sceneToJson(s));
  const mb::GridShape g = s.fluid.shape();
  const Vec3d liquidC = g.origin + Vec3d(0.3, 0.3, 0.5), smokeC = g.origin + Vec3d(0.7, 0.7, 0.5);
  const double r = 0.2;
  mb::Array3f rho, T, phi;
  mb::test::fill(g, rho, [&](const Vec3d& p) { return std::max(0.0, 0.15 - (p - smokeC).norm()); });
  mb::test::fill(g, T, [&](const Vec3d& p) { return (p - smokeC).norm() < 0.1 ? 1500.0 : 293.15; });
  mb::test::fill(g, phi, [&](const Vec3d& p) { return (p - liquidC).norm() - r; });
  const float band = float(3 * g.dx);
  mb::writeVdbFrame(dir / "frames" / "fluid.0001.vdb", g,
                    {{"density", &rho, false, 0.0f, 1e-4f}, {"temperature", &T, false, 293.15f, 0.5f},
                     {"surface", &phi, true, band, 0.0f}}, {});
  // Blender bounds a volume by the 8^3 leaves that hold the grids' active voxels, measured between the
  // outermost voxel centres: computed here from the fields, it checks the axes and the offset.
  Eigen::Vector3i ilo = Eigen::Vector3i::Constant(1 << 20), ihi = -ilo;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i)
        if (rho(i, j, k) > 1e-4f || std::abs(T(i, j, k) - 293.15f) > 0.5f || std::abs(phi(i, j, k)) < band) {
          ilo = ilo.cwiseMin(Eigen::Vector3i(i, j, k));
          ihi = ihi.cwiseMax(Eigen::Vector3i(i, j, k));
        }
  for (int d = 0; d < 3; ++d) {
    ilo[d] = ilo[d] / 8 * 8;
    ihi[d] = ihi[d] / 8 * 8 + 7;
  }
  const Vec3d lo = g.cellCenter(ilo.x(), ilo.y(), ilo.z()), hi = g.cellCenter(ihi.x(), ihi.y(), ihi.z());
  // A solid: a tetrahedron-ish mesh with the properties the engine writes.
  const std::vector<Vec3f> v = {{0.4f, 0.1f, -0.3f}, {0.7f, 0.1f, -0.3f}, {0.55f, 0.4f, -0.2f}, {0.55f, 0.1f, 0.1f}};
  const std::vector<std::array<int, 3>> f = {{0, 1, 2}, {0, 3, 1}, {1, 3, 2}, {0, 2, 3}};
  const std::vector<float> temp = {273, 300, 400, 500}, reac = {0, 0.5f, 1, 0}, vx = {0, 0, 0, 0};
  mb::writePly(dir / "frames" / "block.0001.ply", v, f, {{"temperature", &temp}, {"reaction", &reac}, {"vx", &vx}});
  std::vector<Vec3f> drops;
  for (int i = 0; i < 10; ++i) drops.push_back(Vec3f(0.5f + 0.02f * i, 0.5f, 0.0f));
  const std::vector<float> radius(drops.size(), 0.01f);
  mb::writePly(dir / "frames" / "particles.0001.ply", drops, {}, {{"radius", &radius}});

  const fs::path report = dir / "report.json", render = dir / "render.png";
  const std::string cmd = "blender -b --factory-startup --python " + std::string(MELTBURN_SOURCE_DIR) +
                          "/scripts/blender_import.py -- " + dir.string() + " --frame 1 --size 96x54 --samples 4 --render " +
                          render.string() + " --report " + report.string() + " > " + (dir / "blender.log").string() + " 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << mb::readFile(dir / "blender.log");
  const json rep = json::parse(mb::readFile(report));

  EXPECT_EQ(rep["grids"], json({"density", "surface", "temperature"}));
  Vec3d blo, bhi;
  zUpBox(lo, hi, blo, bhi);
  expectBox(rep["volume_bbox"], blo, bhi, 1e-4, "volume");
  // The liquid meshed from `surface`: the sphere's box, within a cell.
  ASSERT_GT(rep["liquid"]["vertices"].get<int>(), 100);
  zUpBox(liquidC - Vec3d::Constant(r), liquidC + Vec3d::Constant(r), blo, bhi);
  expectBox(rep["liquid"]["bbox"], blo, bhi, g.dx, "liquid");
  // The solid: every vertex and property, placed in Z-up.
  const json& block = rep["meshes"]["block"];
  EXPECT_EQ(block["vertices"].get<int>(), 4);
  EXPECT_EQ(block["faces"].get<int>(), 4);
  EXPECT_EQ(block["attributes"], json({"reaction", "temperature", "vx"}));
  Vec3d plo = Vec3d::Constant(1e30), phi_ = -plo;
  for (const Vec3f& p : v) { plo = plo.cwiseMin(p.cast<double>()); phi_ = phi_.cwiseMax(p.cast<double>()); }
  zUpBox(plo, phi_, blo, bhi);
  expectBox(block["bbox"], blo, bhi, 1e-5, "block");
  EXPECT_EQ(rep["spray"]["points"].get<int>(), 10);
  EXPECT_TRUE(fs::exists(dir / "blender" / "bake.blend"));

  const mb::RgbImage img = mb::readPng(render);
  EXPECT_EQ(img.width, 96);
  EXPECT_EQ(img.height, 54);
  int lo8 = 255, hi8 = 0;
  for (std::uint8_t c : img.rgb) { lo8 = std::min<int>(lo8, c); hi8 = std::max<int>(hi8, c); }
  EXPECT_GT(hi8 - lo8, 40) << "the render is blank";
  if (!HasFailure()) fs::remove_all(dir);  // kept for a look when something failed
}

}  // namespace
