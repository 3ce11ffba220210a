// Level-set tool costs: HJ-WENO5 + TVD-RK3 advection (one substep = three WENO passes), motion in the
// normal direction and PDE reinitialization, per cell, at 64^3 and 128^3 on 1 and 2 threads.
// BM_AdvectWeno5Rk3Band runs the band-limited advection (band 6) on the same sphere.
// The counter time_per_cell is the wall time of one call divided by the cell count (printed with an SI
// prefix: "150n" = 150 ns). Dense: every cell of the grid is updated.
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>

#include "engine/levelset/evolve.h"

namespace {

using namespace mb;

struct Setup {
  GridShape g;
  Array3f phi, u, v, w;
  explicit Setup(int n) {
    g.nx = g.ny = g.nz = n;
    g.dx = 1.0 / n;
    phi.resize(n, n, n);
    const Vec3d c(0.5, 0.55, 0.5);
    for (int k = 0; k < n; ++k)
      for (int j = 0; j < n; ++j)
        for (int i = 0; i < n; ++i) phi(i, j, k) = float((g.cellCenter(i, j, k) - c).norm() - 0.3);
    // Rigid rotation about the z axis plus a drift in z (every axis upwinded).
    u.resize(n + 1, n, n); v.resize(n, n + 1, n); w.resize(n, n, n + 1, 0.2f);
    for (int k = 0; k < n; ++k)
      for (int j = 0; j < n; ++j)
        for (int i = 0; i <= n; ++i) u(i, j, k) = float(-((j + 0.5) * g.dx - 0.5));
    for (int k = 0; k < n; ++k)
      for (int j = 0; j <= n; ++j)
        for (int i = 0; i < n; ++i) v(i, j, k) = float((i + 0.5) * g.dx - 0.5);
  }
};

void setCounters(benchmark::State& state, const GridShape& g) {
  state.counters["time_per_cell"] = benchmark::Counter(double(g.cellCount()) * double(state.iterations()),
                                                       benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  state.counters["threads"] = double(state.range(1));
}

void BM_AdvectWeno5Rk3(benchmark::State& state) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(state.range(1)));
  Setup s(int(state.range(0)));
  LevelSetWorkspace ws;
  // dt small enough for exactly one substep: the figure is one RK3 step (3 WENO5 passes).
  const double dt = 0.4 * s.g.dx / 1.2;
  Array3f phi = s.phi;
  for (auto _ : state) {
    advectLevelSet(s.g, s.u, s.v, s.w, dt, phi, ws, 0.5);
    benchmark::DoNotOptimize(phi.data.data());
  }
  setCounters(state, s.g);
}

/// The band-limited advection (band 6 cells, the particle level set's) on the same sphere: time per grid
/// cell (compare with BM_AdvectWeno5Rk3's for the ratio) and per updated cell.
void BM_AdvectWeno5Rk3Band(benchmark::State& state) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(state.range(1)));
  Setup s(int(state.range(0)));
  LevelSetWorkspace ws;
  const double dt = 0.4 * s.g.dx / 1.2;
  Array3f phi = s.phi;
  for (auto _ : state) {
    advectLevelSetBand(s.g, s.u, s.v, s.w, dt, phi, ws, 6.0, 0.5);
    benchmark::DoNotOptimize(phi.data.data());
  }
  setCounters(state, s.g);
  std::size_t updated = 0;
  for (std::size_t r = 0; r + 2 < ws.bandRuns.size(); r += 3) updated += ws.bandRuns[r + 2] - ws.bandRuns[r + 1];
  state.counters["band_fraction"] = double(updated) / double(s.g.cellCount());
  state.counters["time_per_band_cell"] = benchmark::Counter(double(updated) * double(state.iterations()),
                                                            benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}

void BM_NormalSpeedWeno5Rk3(benchmark::State& state) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(state.range(1)));
  Setup s(int(state.range(0)));
  LevelSetWorkspace ws;
  const double dt = 0.25 * s.g.dx;  // one substep at V = 1
  for (auto _ : state) {
    evolveNormalSpeed(s.g, 1.0f, dt, s.phi, ws, 0.5);
    benchmark::DoNotOptimize(s.phi.data.data());
  }
  setCounters(state, s.g);
}

void BM_ReinitPdeOneIteration(benchmark::State& state) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(state.range(1)));
  Setup s(int(state.range(0)));
  LevelSetWorkspace ws;
  PdeReinitOptions opt;
  opt.iterations = 1;  // per pseudo-time step; the default band of 5 takes 28
  for (auto _ : state) {
    reinitializePde(s.g, s.phi, ws, opt);
    benchmark::DoNotOptimize(s.phi.data.data());
  }
  setCounters(state, s.g);
}

}  // namespace

BENCHMARK(BM_AdvectWeno5Rk3)->ArgsProduct({{64, 128}, {1, 2}})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_AdvectWeno5Rk3Band)->ArgsProduct({{64, 128}, {1, 2}})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_NormalSpeedWeno5Rk3)->ArgsProduct({{64, 128}, {1, 2}})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ReinitPdeOneIteration)->ArgsProduct({{64, 128}, {1, 2}})->Unit(benchmark::kMillisecond)->UseRealTime();

BENCHMARK_MAIN();
