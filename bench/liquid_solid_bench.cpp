// The liquid against the solids (issues 11, 12): the extension of the liquid's level set into the solid
// cells (extendIntoCells, run by liquid_in_solids every substep) on a 128^3 grid with the paper's torus
// scaled to fill half of it, against a plain pass over the grid (levelSetVolume) measured in the same run;
// and the spray's contact with a deformable solid (collideRemovedParticlesWithDeformedSolid) for 10K
// droplets in the box of the 20K-tetrahedron torus. Args: threads.
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>

#include <cstdint>
#include <memory>
#include <random>

#include "engine/levelset/extrapolate.h"
#include "engine/levelset/geometry.h"
#include "engine/levelset/shape.h"
#include "engine/mesh/material_grid.h"
#include "engine/mesh/tet_mesh.h"
#include "engine/particles/removed_particles.h"

namespace mb {
namespace {

ShapeDef torus(const Vec3d& centre, double R, double r) {
  ShapeDef s;
  s.kind = ShapeKind::Torus;
  s.center = centre;
  s.axis = Vec3d::UnitZ();
  s.radius = R;
  s.minorRadius = r;
  return s;
}

struct GridSetup {
  GridShape g;
  Array3f phi;
  Array3u8 kinds;
  std::size_t solidCells = 0;
  GridSetup() {
    g.nx = g.ny = g.nz = 128;
    g.dx = 1.0 / 128;
    phi.resize(g.nx, g.ny, g.nz);
    kinds.resize(g.nx, g.ny, g.nz, 0);
    const ShapeDef s = torus(Vec3d::Constant(0.5), 0.25, 0.1);
    for (int k = 0; k < g.nz; ++k)
      for (int j = 0; j < g.ny; ++j)
        for (int i = 0; i < g.nx; ++i) {
          const Vec3d x = g.cellCenter(i, j, k);
          phi(i, j, k) = float(std::clamp(x.y() - 0.55, -6 * g.dx, 6 * g.dx));  // a pool's surface through it
          if (signedDistance(s, x) < 0) { kinds(i, j, k) = 1; ++solidCells; }
        }
  }
};

GridSetup& gridSetup() {
  static GridSetup s;
  return s;
}

void BM_ExtendIntoSolidCells(benchmark::State& state) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(state.range(0)));
  GridSetup& s = gridSetup();
  CellExtensionWorkspace ws;
  Array3f q = s.phi;
  for (auto _ : state) {
    extendIntoCells(s.g, s.kinds, 1, float(6 * s.g.dx), q, ws);
    benchmark::DoNotOptimize(q.data.data());
  }
  state.counters["solid_cells"] = double(s.solidCells);
  state.counters["ns_per_solid_cell"] =
      benchmark::Counter(double(s.solidCells) * 1e-9, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_ExtendIntoSolidCells)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond);

// The reference: one pass over the whole grid reading phi and the kinds (the liquid volume outside solids).
void BM_LevelSetVolumeOutsideSolids(benchmark::State& state) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(state.range(0)));
  GridSetup& s = gridSetup();
  for (auto _ : state) benchmark::DoNotOptimize(levelSetVolume(s.g, s.phi, s.kinds, 1));
}
BENCHMARK(BM_LevelSetVolumeOutsideSolids)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond);

struct TorusSetup {
  ShapeDef shape = torus(Vec3d(0.5, 0.45, 0.5), 0.15, 0.06);
  BccLattice lat;
  MaterialGrid phi;
  TetMesh mesh;
  std::vector<double> x, v;
  RemovedParticles droplets;
  GridShape g;
  TorusSetup() {
    lat = bccLatticeAround(shape.center - Vec3d(0.21, 0.21, 0.06), shape.center + Vec3d(0.21, 0.21, 0.06), 0.04, 1);
    buildMaterialGrid(lat.cells * lat.unitsPerCell() + Vec3i::Ones(), lat.unit(), float(lat.h0 + 4 * lat.unit()),
                      [&](const Vec3i& l) { return signedDistance(shape, lat.position(l)); }, phi);
    mesh = buildTetMesh(lat, [&](const Vec3d& p) { return signedDistance(shape, p); });
    for (const Vec3f& X : mesh.nodeMaterial) {
      x.insert(x.end(), {double(X.x()) + 0.1, double(X.y()), double(X.z())});  // moved 0.1 m along x
      v.insert(v.end(), {0.5, -0.2, 0.0});
    }
    g.nx = g.ny = g.nz = 64;
    g.dx = 1.0 / 64;
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> u(-1, 1);
    for (int n = 0; n < 10000; ++n)
      droplets.push(Vec3f(0.6f + 0.21f * u(rng), 0.45f + 0.21f * u(rng), 0.5f + 0.06f * u(rng)), Vec3f(0, -1, 0), float(0.2 * g.dx));
  }
};

void BM_SprayOnDeformedTorus(benchmark::State& state) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(state.range(0)));
  static TorusSetup s;
  DeformedContactWorkspace ws;
  std::size_t hits = 0;
  for (auto _ : state) {
    RemovedParticles rp = s.droplets;  // a fresh copy each time (about 0.3 MB)
    hits = collideRemovedParticlesWithDeformedSolid(s.g, s.phi, s.lat, s.mesh, s.x, s.v, 0.5, rp, ws);
    benchmark::DoNotOptimize(rp.position.data());
  }
  state.counters["tets"] = double(s.mesh.tets.size());
  state.counters["in_contact"] = double(hits);
  state.counters["ns_per_droplet"] =
      benchmark::Counter(double(s.droplets.size()) * 1e-9, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_SprayOnDeformedTorus)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace mb

BENCHMARK_MAIN();
