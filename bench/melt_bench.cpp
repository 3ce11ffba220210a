// Melting into liquid (paper section VI): the cost of finding the particles a melting solid releases in
// one step, for spheres of radius 0.2 m and 0.4 m at the same fluid dx (1/64 m, 64 particles per cell)
// and lattice. The larger sphere has 4x the surface and 8x the volume; the per-step cost should follow
// the surface (args: radius in cm, threads). Counters: particles held, escaped per step, ns per particle
// held and per m^2 of surface.
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>

#include <map>
#include <memory>
#include <numbers>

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

}  // namespace
}  // namespace mb

BENCHMARK_MAIN();
