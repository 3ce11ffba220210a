// The preview (issue 14): one 640x360 frame rendered from the files of a 128^3 bake, reading included
// (that is what `meltburn preview` does per frame). Target: at most 1 s on 2 threads.
//
// The frame is synthetic but busier than a shipped scene's: a plume of smoke filling a third of the
// box with a fire at its root (density, temperature, flame), a liquid pool over the floor (surface), a
// 12K-triangle torus with temperature and reaction, and 20K spray particles.
#include <benchmark/benchmark.h>
#include <tbb/task_arena.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <numbers>

#include "engine/io/ply_io.h"
#include "engine/io/vdb_io.h"
#include "engine/io/vdb_render.h"
#include "engine/render/surface_scene.h"
#include "engine/render/preview.h"
#include "engine/scene/scene_def.h"

namespace fs = std::filesystem;
using mb::Vec3d;
using mb::Vec3f;

namespace {

constexpr int kN = 128;

mb::GridShape grid() {
  mb::GridShape g;
  g.nx = g.ny = g.nz = kN;
  g.dx = 1.0 / kN;
  return g;
}

template <class F>
void fill(const mb::GridShape& g, mb::Array3f& a, F f) {
  a.resize(g.nx, g.ny, g.nz);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) a(i, j, k) = float(f(g.cellCenter(i, j, k)));
}

// frames/ with frame 1 (everything) and frame 2 (the smoke plume alone).
const fs::path& frames() {
  static const fs::path dir = [] {
    const fs::path d = fs::temp_directory_path() / ("mb_preview_bench_" + std::to_string(::getpid()));
    fs::create_directories(d);
    const mb::GridShape g = grid();
    mb::Array3f rho, T, flame, phi;
    // A column that widens and wobbles as it rises, with ripples so the marcher cannot skip it.
    const auto plume = [](const Vec3d& p) {
      const double y = p.y();
      const double cx = 0.5 + 0.06 * std::sin(9 * y), cz = 0.5 + 0.05 * std::cos(7 * y);
      const double r = 0.08 + 0.18 * y;
      const double d = std::hypot(p.x() - cx, p.z() - cz) / r;
      const double ripple = 0.75 + 0.25 * std::sin(40 * p.x()) * std::sin(37 * p.y()) * std::sin(43 * p.z());
      return y > 0.1 && d < 1 ? (1 - d * d) * ripple : 0.0;
    };
    fill(g, rho, [&](const Vec3d& p) { return 0.8 * plume(p); });
    fill(g, T, [&](const Vec3d& p) { return 293.15 + 1700 * plume(p) * std::max(0.0, 1 - 2.5 * (p.y() - 0.1)); });
    fill(g, flame, [&](const Vec3d& p) { return plume(p) * std::max(0.0, 1 - 4 * (p.y() - 0.1)); });
    fill(g, phi, [](const Vec3d& p) { return p.y() - 0.12 - 0.01 * std::sin(20 * p.x()); });
    mb::writeVdbFrame(d / "fluid.0001.vdb", g,
                      {{"density", &rho, false, 0.0f, 1e-4f}, {"temperature", &T, false, 293.15f, 0.5f},
                       {"flame", &flame, false, 0.0f, 1e-3f}, {"surface", &phi, true, float(3 * g.dx), 0.0f}}, {});
    mb::writeVdbFrame(d / "fluid.0002.vdb", g, {{"density", &rho, false, 0.0f, 1e-4f}}, {});
    // Torus, 120 x 50 quads.
    std::vector<Vec3f> v;
    std::vector<std::array<int, 3>> f;
    std::vector<float> temp, reac;
    const int nu = 120, nv = 50;
    for (int a = 0; a < nu; ++a)
      for (int b = 0; b < nv; ++b) {
        const double u = 2 * std::numbers::pi * a / nu, w = 2 * std::numbers::pi * b / nv;
        const Vec3d p(0.25 + (0.12 + 0.04 * std::cos(w)) * std::cos(u), 0.3 + 0.04 * std::sin(w), 0.6 + (0.12 + 0.04 * std::cos(w)) * std::sin(u));
        v.push_back(p.cast<float>());
        temp.push_back(float(273 + 300 * (p.y() - 0.26) / 0.08));
        reac.push_back(float(0.5 + 0.5 * std::cos(u)));
        const int i0 = a * nv + b, i1 = ((a + 1) % nu) * nv + b, i2 = ((a + 1) % nu) * nv + (b + 1) % nv, i3 = a * nv + (b + 1) % nv;
        f.push_back({i0, i1, i2});
        f.push_back({i0, i2, i3});
      }
    mb::writePly(d / "torus.0001.ply", v, f, {{"temperature", &temp}, {"reaction", &reac}});
    std::vector<Vec3f> drops;
    std::vector<float> radius;
    for (int i = 0; i < 20000; ++i) {
      const double s = i * 0.618034;
      drops.push_back(Vec3f(float(0.65 + 0.2 * std::fmod(s, 1.0)), float(0.13 + 0.25 * std::fmod(s * 7.31, 1.0)), float(0.3 + 0.4 * std::fmod(s * 3.77, 1.0))));
      radius.push_back(0.0015f);
    }
    mb::writePly(d / "particles.0001.ply", drops, {}, {{"radius", &radius}});
    return d;
  }();
  return dir;
}

void render(benchmark::State& state, int frame) {
  const int threads = int(state.range(0));
  const mb::GridShape g = grid();
  mb::SceneDef scene;
  scene.fluid.size = g.size();
  scene.fluid.resolution = kN;
  const mb::PinholeCamera cam = mb::previewCameraFor(scene, 640, 360);
  const mb::PreviewLook look = mb::previewLookFor(scene);
  const mb::FrameFiles files = mb::frameFiles(frames(), frame);
  tbb::task_arena arena(threads);
  mb::RgbImage img;
  for (auto _ : state) {
    arena.execute([&] { mb::renderPreviewFrame(files, cam, look, img); });
    benchmark::DoNotOptimize(img.rgb.data());
  }
  state.counters["threads"] = threads;
}

// The reading alone (VDB grids, PLY files, Embree's build): what a frame costs before any ray.
void BM_PreviewLoadEverything(benchmark::State& state) {
  const mb::FrameFiles files = mb::frameFiles(frames(), 1);
  tbb::task_arena arena(int(state.range(0)));
  for (auto _ : state) {
    arena.execute([&] {
      mb::VdbFrameGrids grids(files.vdb);
      mb::SurfaceScene surfaces;
      for (const auto& p : files.meshes) {
        const mb::PlyMesh m = mb::readPly(p);
        surfaces.addMesh(m.vertices, m.faces, {}, {});
      }
      const mb::PlyMesh s = mb::readPly(files.spray);
      surfaces.addSpheres(s.vertices, {0.0015f});
      surfaces.commit();
      benchmark::DoNotOptimize(grids.hasVolume());
    });
  }
}

void BM_PreviewFrameEverything(benchmark::State& state) { render(state, 1); }
void BM_PreviewFrameSmoke(benchmark::State& state) { render(state, 2); }

}  // namespace

BENCHMARK(BM_PreviewLoadEverything)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(BM_PreviewFrameEverything)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(3.0);
BENCHMARK(BM_PreviewFrameSmoke)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(3.0);
BENCHMARK_MAIN();
