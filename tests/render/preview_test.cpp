#include "engine/render/preview.h"

#include <gtest/gtest.h>
#include <tbb/task_arena.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <map>
#include <numbers>
#include <sstream>

#include "engine/io/atomic_file.h"
#include "engine/io/ply_io.h"
#include "engine/io/png_io.h"
#include "engine/io/vdb_io.h"
#include "engine/run/runner.h"
#include "engine/scene/scene_json.h"
#include "tests/support/grid_fill.h"

namespace fs = std::filesystem;
using mb::Vec3d;
using mb::Vec3f;

namespace {

fs::path freshDir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("mb_preview_" + std::to_string(::getpid()) + "_" + name);
  fs::remove_all(d);
  fs::create_directories(d / "frames");
  return d;
}

mb::GridShape unitGrid(int n) {
  mb::GridShape g;
  g.nx = g.ny = g.nz = n;
  g.dx = 1.0 / n;
  return g;
}

// Black sky, no floor, white smoke that is thin enough that a pixel's opacity is close to its column
// density: what a test can compare with the field.
mb::PreviewLook measuringLook(double extinction) {
  mb::PreviewLook l;
  l.skyTop = l.skyBottom = Vec3d::Zero();
  l.domainLo = Vec3d::Constant(1);
  l.domainHi = Vec3d::Constant(-1);
  l.volume.smokeColor = Vec3d::Ones();
  l.volume.smokeExtinction = extinction;
  return l;
}

// The preview's opacity at a pixel of a measuringLook picture: its display gamma undone.
double opacity(const mb::RgbImage& img, int x, int y) { return std::pow(img.at(x, y).g / 255.0, 2.2); }

struct Moments {
  double w = 0, mx = 0, my = 0, sx = 0, sy = 0;
  void add(double x, double y, double weight) {
    w += weight; mx += weight * x; my += weight * y; sx += weight * x * x; sy += weight * y * y;
  }
  void finish() {
    mx /= w; my /= w;
    sx = std::sqrt(sx / w - mx * mx);
    sy = std::sqrt(sy / w - my * my);
  }
};

Moments imageMoments(const mb::RgbImage& img) {
  Moments m;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) m.add(x + 0.5, y + 0.5, opacity(img, x, y));
  m.finish();
  return m;
}

// Each cell's density projected to its pixel, weighted by 1/distance^2: a cell of volume dV covers
// dV f^2 / d^2 of picture per unit of path, so this is what the picture's column densities add up to.
Moments projectedMoments(const mb::GridShape& g, const mb::Array3f& rho, const mb::PinholeCamera& cam) {
  Moments m;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        if (rho(i, j, k) <= 0) continue;
        const Vec3d p = g.cellCenter(i, j, k);
        double px, py, depth;
        if (!cam.project(p, px, py, depth)) continue;
        m.add(px, py, rho(i, j, k) / (p - cam.position()).squaredNorm());
      }
  m.finish();
  return m;
}

// Pixels that are not the black sky.
int coveredPixels(const mb::RgbImage& img) {
  int n = 0;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) n += !(img.at(x, y) == mb::Rgb8{0, 0, 0});
  return n;
}

// A sphere's silhouette seen from distance D through a pinhole: a circle of angular radius asin(r/D),
// radius f tan(asin(r/D)) = f r / sqrt(D^2 - r^2) pixels on the picture plane.
double silhouetteArea(double r, double D, double focal) {
  const double R = focal * r / std::sqrt(D * D - r * r);
  return std::numbers::pi * R * R;
}

// An icosahedron subdivided `levels` times, on a sphere: the solid the embedded-surface path draws.
void icosphere(const Vec3d& c, double r, int levels, std::vector<Vec3f>& v, std::vector<std::array<int, 3>>& f) {
  const double t = (1 + std::sqrt(5.0)) / 2;
  std::vector<Vec3d> p = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                          {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  f = {{0, 11, 5}, {0, 5, 1}, {0, 1, 7}, {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
       {3, 9, 4}, {3, 4, 2}, {3, 2, 6}, {3, 6, 8}, {3, 8, 9}, {4, 9, 5}, {2, 4, 11}, {6, 2, 10}, {8, 6, 7}, {9, 8, 1}};
  for (auto& q : p) q.normalize();
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<int, int>, int> mid;
    const auto m = [&](int a, int b) {
      const auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      p.push_back((p[a] + p[b]).normalized());
      return mid[key] = int(p.size()) - 1;
    };
    std::vector<std::array<int, 3>> g;
    for (const auto& tri : f) {
      const int a = m(tri[0], tri[1]), b = m(tri[1], tri[2]), cc = m(tri[2], tri[0]);
      g.push_back({tri[0], a, cc});
      g.push_back({tri[1], b, a});
      g.push_back({tri[2], cc, b});
      g.push_back({a, b, cc});
    }
    f = g;
  }
  v.clear();
  for (const auto& q : p) v.push_back((c + r * q).cast<float>());
}

void writeScene(const fs::path& dir, const mb::GridShape& g) {
  mb::SceneDef s;
  s.fluid.size = g.size();
  s.fluid.resolution = g.nx;
  mb::writeFileAtomic(dir / "scene.json", mb::sceneToJson(s));
}

const Vec3d kCenter(0.5, 0.5, 0.5);

TEST(Preview, SmokeSitsWhereTheDensityIs) {
  const fs::path dir = freshDir("moments");
  const mb::GridShape g = unitGrid(64);
  writeScene(dir, g);
  // An off-centre blob, wider in x than in y: the picture's centroid and spread must follow it.
  mb::Array3f rho;
  const Vec3d c(0.38, 0.61, 0.5), s(0.11, 0.06, 0.08);
  mb::test::fill(g, rho, [&](const Vec3d& p) {
    const Vec3d q = (p - c).cwiseQuotient(s);
    const double v = 0.5 * std::exp(-0.5 * q.squaredNorm());
    return v > 1e-4 ? v : 0.0;
  });
  mb::writeVdbFrame(dir / "frames" / "fluid.0001.vdb", g, {{"density", &rho, false, 0.0f, 1e-4f}}, {});
  const mb::PinholeCamera cam(Vec3d(0.5, 0.5, 3.0), kCenter, 30.0, 320, 180);
  mb::RgbImage img;
  mb::renderPreviewFrame(mb::frameFiles(dir / "frames", 1), cam, measuringLook(1.0), img);
  const Moments a = imageMoments(img), b = projectedMoments(g, rho, cam);
  std::cout << "blob centroid: picture (" << a.mx << ", " << a.my << ") px, density (" << b.mx << ", " << b.my
            << "); spread ratio x " << a.sx / b.sx << ", y " << a.sy / b.sy << "\n";
  EXPECT_NEAR(a.mx, b.mx, 0.5);
  EXPECT_NEAR(a.my, b.my, 0.5);
  EXPECT_NEAR(a.sx / b.sx, 1.0, 0.03);
  EXPECT_NEAR(a.sy / b.sy, 1.0, 0.03);
  EXPECT_GT(a.sx, 1.5 * a.sy);  // the blob's shape, not just its place
  if (!HasFailure()) fs::remove_all(dir);
}

TEST(Preview, SphereSilhouettesCoverPiRSquared) {
  const fs::path dir = freshDir("sphere");
  const mb::GridShape g = unitGrid(96);
  writeScene(dir, g);
  const double r = 0.25, D = 2.5;
  // Frame 1: the liquid's level set; 2: a solid's PLY surface; 3: one spray particle of radius r.
  mb::Array3f phi;
  mb::test::fill(g, phi, [&](const Vec3d& p) { return (p - kCenter).norm() - r; });
  mb::writeVdbFrame(dir / "frames" / "fluid.0001.vdb", g, {{"surface", &phi, true, float(3 * g.dx), 0.0f}}, {});
  std::vector<Vec3f> v;
  std::vector<std::array<int, 3>> f;
  icosphere(kCenter, r, 5, v, f);
  const std::vector<float> temperature(v.size(), 300.0f);
  mb::writePly(dir / "frames" / "ball.0002.ply", v, f, {{"temperature", &temperature}});
  const std::vector<Vec3f> one = {kCenter.cast<float>()};
  const std::vector<float> radius = {float(r)};
  mb::writePly(dir / "frames" / "particles.0003.ply", one, {}, {{"radius", &radius}});

  const mb::PinholeCamera cam(kCenter + Vec3d(0, 0, D), kCenter, 30.0, 640, 360);
  const double expected = silhouetteArea(r, D, cam.focalPixels());
  ASSERT_GT(expected, 10000.0);  // big enough that pixel counting resolves 2%
  for (int frame = 1; frame <= 3; ++frame) {
    mb::RgbImage img;
    mb::renderPreviewFrame(mb::frameFiles(dir / "frames", frame), cam, measuringLook(1.0), img);
    const double ratio = coveredPixels(img) / expected;
    std::cout << "sphere silhouette, frame " << frame << " (1 level set, 2 PLY, 3 spray): " << ratio << " of pi R^2 = " << expected << " px\n";
    EXPECT_NEAR(ratio, 1.0, 0.02) << "frame " << frame;
  }
  if (!HasFailure()) fs::remove_all(dir);
}

// Every kind of thing the preview draws in one frame.
fs::path busyFrame() {
  const fs::path dir = freshDir("busy");
  const mb::GridShape g = unitGrid(48);
  writeScene(dir, g);
  mb::Array3f rho, T, flame, phi;
  mb::test::fill(g, rho, [](const Vec3d& p) { return std::max(0.0, 0.3 - (p - Vec3d(0.5, 0.7, 0.5)).norm()); });
  mb::test::fill(g, T, [](const Vec3d& p) { return 293.15 + 2500 * std::max(0.0, 0.25 - (p - Vec3d(0.5, 0.4, 0.5)).norm()); });
  mb::test::fill(g, flame, [](const Vec3d& p) { return std::max(0.0, 1 - 5 * (p - Vec3d(0.5, 0.4, 0.5)).norm()); });
  mb::test::fill(g, phi, [](const Vec3d& p) { return p.y() - 0.15; });
  mb::writeVdbFrame(dir / "frames" / "fluid.0001.vdb", g,
                    {{"density", &rho, false, 0.0f, 1e-4f}, {"temperature", &T, false, 293.15f, 0.5f},
                     {"flame", &flame, false, 0.0f, 1e-3f}, {"surface", &phi, true, float(3 * g.dx), 0.0f}}, {});
  std::vector<Vec3f> v;
  std::vector<std::array<int, 3>> f;
  icosphere(Vec3d(0.3, 0.3, 0.6), 0.1, 3, v, f);
  std::vector<float> temperature(v.size()), reaction(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) {
    temperature[i] = 273.0f + 600.0f * v[i].y();
    reaction[i] = v[i].x() > 0.3f ? 1.0f : 0.0f;
  }
  mb::writePly(dir / "frames" / "ball.0001.ply", v, f, {{"temperature", &temperature}, {"reaction", &reaction}});
  std::vector<Vec3f> drops;
  for (int i = 0; i < 200; ++i) drops.push_back(Vec3f(0.6f + 0.001f * i, 0.2f + 0.0015f * i, 0.5f));
  const std::vector<float> radius(drops.size(), 0.004f);
  mb::writePly(dir / "frames" / "particles.0001.ply", drops, {}, {{"radius", &radius}});
  return dir;
}

TEST(Preview, SameBytesAtOneAndTwoThreads) {
  const fs::path dir = busyFrame();
  mb::SceneDef scene = mb::loadScene(dir / "scene.json");
  const mb::PinholeCamera cam = mb::previewCameraFor(scene, 320, 180);
  const mb::PreviewLook look = mb::previewLookFor(scene);
  mb::RgbImage one, two;
  tbb::task_arena(1).execute([&] { mb::renderPreviewFrame(mb::frameFiles(dir / "frames", 1), cam, look, one); });
  tbb::task_arena(2).execute([&] { mb::renderPreviewFrame(mb::frameFiles(dir / "frames", 1), cam, look, two); });
  ASSERT_EQ(one.rgb.size(), two.rgb.size());
  EXPECT_TRUE(one.rgb == two.rgb);
  mb::writePng(dir / "one.png", one);
  mb::writePng(dir / "two.png", two);
  EXPECT_EQ(mb::readFile(dir / "one.png"), mb::readFile(dir / "two.png"));
  // The frame is not blank: fire, smoke, water and the solid all changed pixels from the sky.
  int lit = 0;
  for (int y = 0; y < one.height; ++y)
    for (int x = 0; x < one.width; ++x) lit += one.at(x, y).r > 60;
  EXPECT_GT(lit, one.width * one.height / 50);
  if (!HasFailure()) fs::remove_all(dir);
}

TEST(Preview, ContactSheetHasOneLabelledTilePerFrame) {
  mb::RgbImage a, b;
  a.resize(64, 36, {200, 0, 0});
  b.resize(64, 36, {0, 0, 200});
  const mb::RgbImage sheet = mb::contactSheet({{1, &a}, {13, &b}}, 32, 6);
  EXPECT_EQ(sheet.width, 2 * (32 + 4) + 4);
  EXPECT_EQ(sheet.height, 18 + 8);
  EXPECT_EQ(sheet.at(4 + 30, 4 + 15), (mb::Rgb8{200, 0, 0}));   // first tile, away from its label
  EXPECT_EQ(sheet.at(40 + 30, 4 + 15), (mb::Rgb8{0, 0, 200}));  // second tile
  EXPECT_EQ(sheet.at(40 + 2 + 2, 4 + 2), (mb::Rgb8{255, 255, 255}));  // the top of the "1" of "13" (glyph column 2)
}

std::string cli(const std::string& args) {
  return std::string(MELTBURN_CLI) + " " + args + " 2>/dev/null";
}

// The smoke plume as shipped, baked a few frames through the command: the preview of its own files puts
// the smoke where the bake's density is, and gives the same PNG at 1 and 2 threads.
TEST(Preview, KnownSceneThroughTheCommand) {
  const fs::path dir = fs::temp_directory_path() / ("mb_preview_" + std::to_string(::getpid()) + "_plume");
  fs::remove_all(dir);
  const std::string scene = std::string(MELTBURN_SOURCE_DIR) + "/scenes/smoke_plume.json";
  ASSERT_EQ(std::system(cli("run " + scene + " --out " + dir.string() + " --frames 10 --threads 2 --quiet --preview").c_str()), 0);
  for (const char* f : {"0001.png", "0010.png", "sheet.png"}) EXPECT_TRUE(fs::exists(dir / "preview" / f)) << f;
  const std::string two = mb::readFile(dir / "preview" / "0010.png");
  ASSERT_EQ(std::system(cli("preview " + dir.string() + " --frames 10:10 --threads 1 --no-movie").c_str()), 0);
  EXPECT_EQ(mb::readFile(dir / "preview" / "0010.png"), two);
  // Bad arguments exit 2: an empty range, a size that is not WxH, a directory that is not a bake.
  const auto status = [](const std::string& args) { return WEXITSTATUS(std::system(cli(args).c_str())); };
  EXPECT_EQ(status("preview " + dir.string() + " --frames 12:11"), 2);
  EXPECT_EQ(status("preview " + dir.string() + " --size 640"), 2);
  EXPECT_EQ(status("preview " + (dir / "frames").string()), 2);
  EXPECT_EQ(status("plot " + dir.string() + " " + (dir / "frames").string()), 2);
  EXPECT_EQ(status("plot " + dir.string() + " --out " + (dir / "stats.png").string()), 0);
  EXPECT_TRUE(fs::exists(dir / "stats.png"));

  const mb::SceneDef s = mb::loadScene(dir / "scene.json");
  const mb::GridShape g = s.fluid.shape();
  const mb::PinholeCamera cam = mb::previewCameraFor(s, 640, 360);
  mb::RgbImage img;
  mb::renderPreviewFrame(mb::frameFiles(dir / "frames", 10), cam, measuringLook(0.5), img);
  const mb::Array3f* rho = nullptr;
  const auto grids = mb::readVdbScalars(dir / "frames" / "fluid.0010.vdb", g);
  for (const auto& gr : grids)
    if (gr.name == "density") rho = &gr.data;
  ASSERT_NE(rho, nullptr);
  const Moments a = imageMoments(img), b = projectedMoments(g, *rho, cam);
  std::cout << "plume frame 10 centroid: picture (" << a.mx << ", " << a.my << ") px, density (" << b.mx << ", " << b.my
            << "); spread ratio x " << a.sx / b.sx << ", y " << a.sy / b.sy << "\n";
  EXPECT_NEAR(a.mx, b.mx, 1.0);
  EXPECT_NEAR(a.my, b.my, 1.0);
  EXPECT_NEAR(a.sx / b.sx, 1.0, 0.05);
  EXPECT_NEAR(a.sy / b.sy, 1.0, 0.05);
  if (!HasFailure()) fs::remove_all(dir);
}

TEST(Preview, BakeWithoutFramesInRangeIsAnError) {
  const fs::path dir = freshDir("empty");
  writeScene(dir, unitGrid(8));
  std::ostringstream log;
  mb::PreviewOptions o;
  EXPECT_THROW(mb::writePreview(dir, o, log), mb::IoError);
  EXPECT_THROW(mb::writePreview(dir / "nowhere", o, log), mb::IoError);
  fs::remove_all(dir);
}

}  // namespace
