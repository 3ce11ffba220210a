// Red-green BCC meshing of a torus (R = 0.3, r = 0.1; the paper's Figs. 7 and 10 use 22K and 160K
// tetrahedra) at about 22K, 160K and 1M tetrahedra: tetrahedra per second for the whole fill +
// refinement + green closure, bytes per tetrahedron, and marching tetrahedra on the result. "Fresh"
// builds a new mesh each time (first remesh: page faults included); "Reuse" keeps one TetMesher and
// one TetMesh, as a remeshing system does step after step.
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>

#include "components/solid_mesh.h"
#include "engine/core/simulation.h"
#include "engine/levelset/shape.h"
#include "engine/mesh/marching_tets.h"
#include "engine/mesh/tet_mesh.h"
#include "engine/levelset/evolve.h"
#include "engine/levelset/reinit.h"
#include "engine/mesh/material_grid.h"

#include <chrono>
#include <numbers>

namespace {

using namespace mb;

struct Case {
  double h0;
  int depth;
};
// Chosen so that the kept tetrahedra are about 22K, 160K and 1M (band factor 0.5).
constexpr Case kCases[3] = {{0.07, 1}, {0.06, 2}, {0.05, 3}};

ShapeDef torus() {
  ShapeDef s;
  s.kind = ShapeKind::Torus;
  s.axis = Vec3d(0, 0, 1);
  s.radius = 0.3;
  s.minorRadius = 0.1;
  return s;
}

BccLattice lattice(const Case& c) {
  const ShapeDef s = torus();
  Vec3d lo, hi;
  shapeBounds(s, lo, hi);
  return bccLatticeAround(lo, hi, c.h0, c.depth, 2);
}

TetRefineParams params() {
  TetRefineParams p;
  p.bandFactor = 0.5;
  return p;
}

void report(benchmark::State& state, const TetMesh& m, std::size_t extraBytes) {
  state.counters["tets"] = double(m.tetCount());
  state.counters["nodes"] = double(m.nodeCount());
  state.counters["tets_per_s"] = benchmark::Counter(double(m.tetCount()), benchmark::Counter::kIsIterationInvariantRate);
  state.counters["bytes_per_tet"] = double(m.bytes() + extraBytes) / double(m.tetCount());
  state.counters["threads"] = double(state.range(1));
}

void BM_TetMeshFresh(benchmark::State& state) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(state.range(1)));
  const ShapeDef s = torus();
  const BccLattice lat = lattice(kCases[state.range(0)]);
  const MaterialPhi phi = [&](const Vec3d& x) { return signedDistance(s, x); };
  TetMesh m;
  for (auto _ : state) {
    m = buildTetMesh(lat, phi, params());
    benchmark::DoNotOptimize(m.tets.data());
  }
  report(state, m, 0);
}

void BM_TetMeshReuse(benchmark::State& state) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(state.range(1)));
  const ShapeDef s = torus();
  const BccLattice lat = lattice(kCases[state.range(0)]);
  const MaterialPhi phi = [&](const Vec3d& x) { return signedDistance(s, x); };
  TetMesher mesher;
  TetMesh m;
  mesher.build(lat, phi, params(), m);
  for (auto _ : state) {
    mesher.build(lat, phi, params(), m);
    benchmark::DoNotOptimize(m.tets.data());
  }
  report(state, m, mesher.scratchBytes());
}

void BM_MarchingTets(benchmark::State& state) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(state.range(1)));
  const ShapeDef s = torus();
  const TetMesh m = buildTetMesh(lattice(kCases[state.range(0)]), [&](const Vec3d& x) { return signedDistance(s, x); },
                                 params());
  std::size_t tris = 0;
  for (auto _ : state) {
    const EmbeddedSurface surf = marchingTetrahedra(m, m.nodePhi);
    tris = surf.triangles.size();
    benchmark::DoNotOptimize(surf.vertices.data());
  }
  state.counters["triangles"] = double(tris);
  state.counters["tets_per_s"] = benchmark::Counter(double(m.tetCount()), benchmark::Counter::kIsIterationInvariantRate);
  state.counters["threads"] = double(state.range(1));
}

// One remesh after a melting step, as the engine runs it (the remesh system: mesh rebuilt from the
// material level set, nodal data transferred, surface marched and its volume summed), on the torus
// melting at a constant rate. Reports ms per remesh against the number of surface triangles.
void BM_RemeshAfterMelt(benchmark::State& state) {
  const Case c = kCases[state.range(0)];
  SceneDef scene;
  scene.name = "remesh";
  scene.fps = 100;
  scene.maxDt = 0.01;
  scene.fluid.resolution = 4;
  scene.fluid.size = Vec3d(1, 1, 1);
  SolidDef solid;
  solid.name = "torus";
  solid.shape = torus();
  solid.shape.center = Vec3d(0.5, 0.5, 0.5);
  solid.latticeSpacing = c.h0;
  solid.refinementLevels = c.depth;
  solid.meltRate = 0.01;
  scene.solids.push_back(solid);
  SimulationOptions o;
  o.threads = static_cast<int>(state.range(1));
  Simulation sim(scene, o);
  double remesh = 0;
  int frames = 0;
  FrameReport r;
  for (auto _ : state) {
    r = sim.stepFrame();  // one substep per frame
    for (const auto& [name, sec] : r.systemSeconds)
      if (name == "remesh") remesh += sec;
    ++frames;
  }
  state.counters["remesh_ms"] = remesh / frames * 1e3;
  state.counters["tets"] = double(r.solids.at(0).elements);
  state.counters["surface_triangles"] = double(sim.world().all<SolidMesh>().at(0).surface.triangles.size());
  state.counters["threads"] = double(state.range(1));
}

// One step of the solids' temperature-driven level-set update (solid_level_set: WENO5 normal speed,
// then reinitialisation and re-banding) on the torus's material level set, sparse band against the
// dense box of lattice points the engine used before (same spacing, same band of 2 h0 for the dense
// reinitialisation as the old system, fast sweeping to convergence; the band sweeps one round, as
// solid_level_set does). Two refinement levels and h0 = 0.08, 0.04, 0.02 m: unit 0.01, 0.005, 0.0025 m.
// The band is h0 + 4 units wide on each side (the mesher needs exact |phi| up to h0), a fixed number of
// points at fixed depth, so its size follows the surface as h0 shrinks; deeper refinement at fixed h0
// thickens it in points. The dense step is timed once, at the first two sizes only (seconds beyond).
// Counters: ms per step, bytes (state + workspaces), and both per surface point (torus area / unit^2).
void BM_MaterialLevelSetStep(benchmark::State& state) {
  const int depth = 2;
  const double h0 = 0.08 / double(1 << state.range(0));
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(state.range(1)));
  ShapeDef s = torus();
  s.center = Vec3d(0.5, 0.5, 0.5);
  Vec3d lo, hi;
  shapeBounds(s, lo, hi);
  const BccLattice lat = bccLatticeAround(lo, hi, h0, depth, 2);
  const double unit = lat.unit();
  const Vec3i dims = lat.cells * lat.unitsPerCell() + Vec3i::Ones();
  const double dt = 0.01, speed = 0.05;  // 0.5 m/s * 0.01 s: one substep, at most a unit per step
  const float band = float(lat.h0 + 4 * unit);
  MaterialGrid g;
  buildMaterialGrid(dims, unit, band, [&](const Vec3i& l) { return signedDistance(s, lat.position(l)); }, g);
  MaterialGridWorkspace ws;
  std::vector<float> v(g.pointCount(), float(speed)), old;
  const double surfacePoints = 4 * std::numbers::pi * std::numbers::pi * s.radius * s.minorRadius / (unit * unit);
  const double densePoints = double(dims.x()) * dims.y() * dims.z();
  double denseMs = 0;
  if (state.range(0) <= 1) {
    GridShape gs;
    gs.nx = dims.x(); gs.ny = dims.y(); gs.nz = dims.z();
    gs.dx = unit;
    gs.origin = lat.origin - Vec3d::Constant(0.5 * unit);
    Array3f phi, negSpeed, prev;
    phi.resize(gs.nx, gs.ny, gs.nz);
    negSpeed.resize(gs.nx, gs.ny, gs.nz, float(-speed));
    for (int k = 0; k < gs.nz; ++k)
      for (int j = 0; j < gs.ny; ++j)
        for (int i = 0; i < gs.nx; ++i) phi(i, j, k) = float(signedDistance(s, lat.position(Vec3i(i, j, k))));
    LevelSetWorkspace lws;
    ReinitWorkspace rws;
    for (int rep = 0; rep < 2; ++rep) {  // the second step is timed (buffers allocated by the first)
      const auto t0 = std::chrono::steady_clock::now();
      prev.data = phi.data;
      evolveNormalSpeed(gs, negSpeed, dt, phi, lws);
      for (std::size_t i = 0; i < phi.size(); ++i) phi.data[i] = std::max(phi.data[i], prev.data[i]);
      reinitialize(gs, phi, 2 * lat.unitsPerCell(), rws);
      denseMs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() * 1e3;
    }
  }
  double ms = 0;
  int steps = 0;
  for (auto _ : state) {
    const auto t0 = std::chrono::steady_clock::now();
    v.assign(g.pointCount(), float(speed));
    old = g.values;
    evolveBandNormalSpeed(g, v, unit, dt, ws);
    for (std::size_t i = 0; i < old.size(); ++i) g.values[i] = std::max(g.values[i], old[i]);
    reinitializeBand(g, unit, ws, 0.0f, 1);
    ms += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() * 1e3;
    ++steps;
  }
  ms /= steps;
  const std::size_t bytes = g.bytes() + v.capacity() * 4 + old.capacity() * 4 + ws.old.capacity() * 4 +
                            ws.stage1.capacity() * 4 + ws.stage2.capacity() * 4 + ws.dist.capacity() * 8 +
                            ws.fixed.capacity() + ws.keys.capacity() * 8 + ws.values.capacity() * 4 + ws.order.capacity() * 4;
  // Dense: phi, speed, old (4 B each), two RK stages (8 B), reinit distance (8 B, double) and flags (1 B).
  const double denseBytes = densePoints * 29.0;
  state.counters["unit_mm"] = unit * 1e3;
  state.counters["band_points"] = double(g.pointCount());
  state.counters["dense_points"] = densePoints;
  state.counters["surface_points"] = surfacePoints;
  state.counters["band_per_surface_point"] = double(g.pointCount()) / surfacePoints;
  state.counters["sparse_ms"] = ms;
  state.counters["sparse_MB"] = double(bytes) / 1e6;
  state.counters["sparse_B_per_surface_point"] = double(bytes) / surfacePoints;
  state.counters["sparse_ns_per_surface_point"] = ms * 1e6 / surfacePoints;
  state.counters["dense_MB"] = denseBytes / 1e6;
  state.counters["memory_ratio_dense_over_sparse"] = denseBytes / double(bytes);
  if (denseMs > 0) {
    state.counters["dense_ms"] = denseMs;
    state.counters["time_ratio_dense_over_sparse"] = denseMs / ms;
  }
  state.counters["threads"] = double(state.range(1));
}

void sizes(benchmark::internal::Benchmark* b) {
  for (int c = 0; c < 3; ++c)
    for (int t : {1, 2}) b->Args({c, t});
  b->Unit(benchmark::kMillisecond)->UseRealTime();
}

}  // namespace

BENCHMARK(BM_TetMeshFresh)->Apply(sizes);
BENCHMARK(BM_TetMeshReuse)->Apply(sizes);
BENCHMARK(BM_MarchingTets)->Apply(sizes);

BENCHMARK(BM_RemeshAfterMelt)->Apply(sizes)->Iterations(10);
BENCHMARK(BM_MaterialLevelSetStep)->Apply(sizes)->Iterations(3);
BENCHMARK_MAIN();
