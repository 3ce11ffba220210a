// Melting into liquid (paper section VI): the cost of finding the particles a melting solid releases in
// one step, for spheres of radius 0.2 m and 0.4 m at the same fluid dx (1/64 m, 64 particles per cell)
// and lattice. The larger sphere has 4x the surface and 8x the volume; the per-step cost should follow
// the surface (args: radius in cm, threads). Counters: particles held, escaped per step, ns per particle
// held and per m^2 of surface.
// Then the melting examples at the paper's grids (issue 12): Fig. 7 (scenes/paper/melting_elastic_torus_paper.json,
// 242 x 121 x 121, the elastic torus melting as it falls) and Fig. 8 (ice_cubes_hot_stream_paper.json, 100^3, ten
// rigid cubes under a 60 C stream), seconds per frame on 2 threads after warm-up frames that bring the melt
// (Fig. 7) or the stream onto the cubes (Fig. 8), the largest systems, the melt release's share and the
// substeps. The paper: 5-15 minutes per frame; the targets: Fig. 7 20 s, Fig. 8 40 s.
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <map>
#include <memory>
#include <numbers>
#include <string>
#include <vector>

#include "engine/core/simulation.h"
#include "engine/scene/scene_json.h"

#include "engine/levelset/shape.h"
#include "engine/mesh/material_grid.h"
#include "engine/particles/melt_particles.h"

namespace mb {
namespace {

struct MeltSetup {
  BccLattice lattice;
  MaterialGrid phi;
  MeltParticleArrays particles;
  MeltParticleIndex index;
  explicit MeltSetup(double radius) {
    ShapeDef s;
    s.kind = ShapeKind::Sphere;
    s.center = Vec3d::Constant(0.5);
    s.radius = radius;
    lattice = bccLatticeAround(s.center - Vec3d::Constant(radius), s.center + Vec3d::Constant(radius), 0.04, 2);
    const Vec3i pts = lattice.cells * lattice.unitsPerCell() + Vec3i::Ones();
    const float band = float(lattice.h0 + 4 * lattice.unit());
    buildMaterialGrid(pts, lattice.unit(), band, [&](const Vec3i& l) { return signedDistance(s, lattice.position(l)); }, phi);
    GridShape g;
    g.nx = g.ny = g.nz = 64;
    g.dx = 1.0 / 64;
    seedMeltParticles(phi, lattice, g, ParticleLevelSetOptions{}, 0, particles);
    indexMeltParticles(phi, lattice, particles, index);
    shiftBand(phi, float(0.2 * g.dx));  // one substep of melting: 0.2 dx of the front
  }
};

void BM_FindEscapedMeltParticles(benchmark::State& state) {
  const double radius = state.range(0) / 100.0;
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(state.range(1)));
  static std::map<int, std::unique_ptr<MeltSetup>> cache;
  auto& setup = cache[int(state.range(0))];
  if (!setup) setup = std::make_unique<MeltSetup>(radius);
  std::vector<std::uint32_t> out;
  MeltScanWorkspace ws;
  for (auto _ : state) {
    out.clear();
    findEscapedMeltParticles(setup->phi, setup->lattice, setup->particles, setup->index, ws, out);
    benchmark::DoNotOptimize(out.data());
  }
  const double area = 4 * std::numbers::pi * radius * radius;
  state.counters["particles"] = double(setup->particles.size());
  state.counters["escaped"] = double(out.size());
  state.counters["ns_per_particle"] =
      benchmark::Counter(double(setup->particles.size()) * 1e-9, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  state.counters["ns_per_m2"] = benchmark::Counter(area * 1e-9, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_FindEscapedMeltParticles)->Args({20, 1})->Args({40, 1})->Args({20, 2})->Args({40, 2})->Unit(benchmark::kMillisecond);

void runPaperScene(benchmark::State& state, const char* name, int warmupFrames) {
  SceneDef scene = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/paper/" + name + ".json");
  scene.output.vdb = false;
  SimulationOptions o;
  o.threads = int(state.range(0));
  Simulation sim(scene, o);
  for (int f = 0; f < warmupFrames; ++f) sim.stepFrame();
  std::map<std::string, double> systems;
  double wall = 0;
  int frames = 0, substeps = 0;
  std::size_t elements = 0, particles = 0;
  for (auto _ : state) {
    const FrameReport r = sim.stepFrame();
    for (const auto& [n, t] : r.systemSeconds) systems[n] += t;
    wall += r.wallSeconds;
    substeps += r.substeps;
    elements = 0;
    for (const auto& so : r.solids) elements += so.elements;
    particles = r.positiveParticles + r.negativeParticles + r.removedParticles;
    ++frames;
  }
  state.counters["frame_s"] = wall / frames;
  state.counters["substeps"] = double(substeps) / frames;
  state.counters["tets"] = double(elements);
  state.counters["liquid_particles"] = double(particles);
  state.counters["melt_release_share"] = systems["melt_release"] / wall;
  std::vector<std::pair<double, std::string>> top;
  for (const auto& [n, t] : systems) top.emplace_back(t / frames, n);
  std::sort(top.rbegin(), top.rend());
  for (std::size_t i = 0; i < std::min<std::size_t>(5, top.size()); ++i) state.counters[top[i].second + "_s"] = top[i].first;
}

// Fig. 7: 22K tetrahedra in the paper; the torus melts from the start.
void BM_Fig7MeltingTorusPaper(benchmark::State& state) { runPaperScene(state, "melting_elastic_torus_paper", 1); }
// Figs. 8 and 9: the stream leaves its tap 0.52 m above the cubes' tops at 1 m/s and reaches them in about
// 0.25 s (6 frames).
void BM_Fig8IceCubesHotStreamPaper(benchmark::State& state) { runPaperScene(state, "ice_cubes_hot_stream_paper", 6); }
BENCHMARK(BM_Fig7MeltingTorusPaper)->Arg(2)->Unit(benchmark::kSecond)->Iterations(2)->UseRealTime();
BENCHMARK(BM_Fig8IceCubesHotStreamPaper)->Arg(2)->Unit(benchmark::kSecond)->Iterations(2)->UseRealTime();

}  // namespace
}  // namespace mb

BENCHMARK_MAIN();
