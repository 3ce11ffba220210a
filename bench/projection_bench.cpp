// The pressure projection on a typical smoke domain (Walls on five sides, Open top, a Solid sphere, a
// random divergent field) at 64^3, 128^3, 256^3 and 1 / 2 threads; and the Poisson matvec against the
// triad bandwidth of bench/triad.h. The free-surface projection (ghost fluid) of a dam break in a closed tank
// at 64^3 and 128^3: iterations, time per projection with the hierarchy reused (a new phi with the same
// Fluid/Air pattern only rewrites the finest diagonal), and the setup a new pattern costs; and the extension
// of the MAC velocity into the air that follows it (extrapolateMacVelocity, band 3 cells).
#include "bench/triad.h"
#include "engine/fluid/projection.h"
#include "engine/levelset/extrapolate.h"
#include "engine/solve/poisson.h"

#include <benchmark/benchmark.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <random>

namespace {

using namespace mb;

struct SmokeScene {
  GridShape g;
  Array3u8 kind;
  DomainBoundary bc;
  Array3f u0, v0, w0;
};

SmokeScene makeScene(int n) {
  SmokeScene s;
  s.g.nx = s.g.ny = s.g.nz = n;
  s.g.dx = 1.0 / n;
  s.kind.resize(n, n, n, std::uint8_t(CellKind::Fluid));
  const double r = n / 6.0;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const double x = i + 0.5 - n / 2.0, y = j + 0.5 - n / 3.0, z = k + 0.5 - n / 2.0;
        if (x * x + y * y + z * z < r * r) s.kind(i, j, k) = std::uint8_t(CellKind::Solid);
      }
  s.bc.fill(BoundaryKind::Wall);
  s.bc[int(Side::YMax)] = BoundaryKind::Open;
  std::mt19937 gen(42);
  std::uniform_real_distribution<float> d(-1.0f, 1.0f);
  s.u0.resize(n + 1, n, n); s.v0.resize(n, n + 1, n); s.w0.resize(n, n, n + 1);
  for (auto* a : {&s.u0, &s.v0, &s.w0}) for (float& x : a->data) x = d(gen);
  return s;
}

void BM_Projection(benchmark::State& state) {
  const int n = int(state.range(0)), threads = int(state.range(1));
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(threads));
  const SmokeScene s = makeScene(n);
  Array3f u = s.u0, v = s.v0, w = s.w0, p;
  PressureProjector proj;
  ProjectionStats st = proj.project(s.g, s.kind, s.bc, 0.01, 1.0, u, v, w, p);  // setup, outside the timing
  state.counters["setup_s"] = st.seconds;
  int iterations = 0;
  for (auto _ : state) {
    state.PauseTiming();
    u.data = s.u0.data; v.data = s.v0.data; w.data = s.w0.data;  // same size: no reallocation
    state.ResumeTiming();
    st = proj.project(s.g, s.kind, s.bc, 0.01, 1.0, u, v, w, p);
    iterations = st.iterations;
  }
  state.counters["iterations"] = iterations;
  state.counters["rel_residual"] = st.relativeResidual;
  state.counters["ns_per_cell"] = benchmark::Counter(double(s.g.cellCount()) * 1e-9,
                                                    benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  state.counters["threads"] = threads;
}
BENCHMARK(BM_Projection)
    ->Args({64, 1})->Args({64, 2})->Args({128, 1})->Args({128, 2})->Args({256, 1})->Args({256, 2})
    ->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(1.0);

/// A dam break: a liquid block (0.41 x 0.63 x 0.38 of the tank, faces inside cells) in a corner of a closed
/// tank, at rest with one step of gravity on its v faces plus a random divergent part (so the solve has
/// work at every scale).
struct DamBreakScene {
  GridShape g;
  Array3f phi;
  Array3u8 solid;
  DomainBoundary bc;
  Array3f u0, v0, w0;
  std::size_t liquidCells = 0;
};

DamBreakScene makeDamBreak(int n) {
  DamBreakScene s;
  s.g.nx = s.g.ny = s.g.nz = n;
  s.g.dx = 1.0 / n;
  s.phi.resize(n, n, n);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const double dx = (i + 0.5) / n - 0.4137, dy = (j + 0.5) / n - 0.6291, dz = (k + 0.5) / n - 0.3773;
        const double ox = std::max(dx, 0.0), oy = std::max(dy, 0.0), oz = std::max(dz, 0.0);
        const double d = std::sqrt(ox * ox + oy * oy + oz * oz) + std::min(std::max({dx, dy, dz}), 0.0);
        s.phi(i, j, k) = float(d);
        s.liquidCells += d < 0;
      }
  s.solid.resize(n, n, n, std::uint8_t(CellKind::Fluid));  // no obstacles
  s.bc.fill(BoundaryKind::Wall);
  std::mt19937 gen(7);
  std::uniform_real_distribution<float> d(-0.1f, 0.1f);
  s.u0.resize(n + 1, n, n); s.v0.resize(n, n + 1, n); s.w0.resize(n, n, n + 1);
  for (auto* a : {&s.u0, &s.v0, &s.w0}) for (float& x : a->data) x = d(gen);
  for (float& x : s.v0.data) x -= float(9.81 * 0.01);
  return s;
}

void BM_FreeSurfaceProjection(benchmark::State& state) {
  const int n = int(state.range(0)), threads = int(state.range(1));
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(threads));
  const DamBreakScene s = makeDamBreak(n);
  Array3f u = s.u0, v = s.v0, w = s.w0, p;
  PressureProjector proj;
  ProjectionStats st = proj.projectFreeSurface(s.g, s.phi, s.solid, s.bc, 0.01, 1000.0, u, v, w, p);  // setup
  state.counters["setup_s"] = st.seconds;
  int iterations = 0;
  for (auto _ : state) {
    state.PauseTiming();
    u.data = s.u0.data; v.data = s.v0.data; w.data = s.w0.data;
    state.ResumeTiming();
    st = proj.projectFreeSurface(s.g, s.phi, s.solid, s.bc, 0.01, 1000.0, u, v, w, p);
    iterations = st.iterations;
  }
  state.counters["iterations"] = iterations;
  state.counters["rel_residual"] = st.relativeResidual;
  state.counters["liquid_fraction"] = double(s.liquidCells) / double(s.g.cellCount());
  state.counters["ns_per_cell"] = benchmark::Counter(double(s.g.cellCount()) * 1e-9,
                                                    benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  state.counters["ns_per_liquid_cell"] = benchmark::Counter(double(s.liquidCells) * 1e-9,
                                                           benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  state.counters["threads"] = threads;
}
BENCHMARK(BM_FreeSurfaceProjection)
    ->Args({64, 1})->Args({64, 2})->Args({128, 1})->Args({128, 2})
    ->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(1.0);

void BM_ExtrapolateMacVelocity(benchmark::State& state) {
  const int n = int(state.range(0)), threads = int(state.range(1));
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(threads));
  const DamBreakScene s = makeDamBreak(n);  // phi in world units (the tank is the unit cube)
  Array3f u = s.u0, v = s.v0, w = s.w0;
  MacExtrapolationWorkspace ws;
  std::size_t written = extrapolateMacVelocity(s.g, s.phi, 3, u, v, w, ws);  // sizes the workspace
  for (auto _ : state) {
    state.PauseTiming();
    u.data = s.u0.data; v.data = s.v0.data; w.data = s.w0.data;
    state.ResumeTiming();
    written = extrapolateMacVelocity(s.g, s.phi, 3, u, v, w, ws);
  }
  state.counters["faces_written"] = double(written);
  state.counters["ns_per_face_written"] = benchmark::Counter(double(written) * 1e-9,
                                                            benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  state.counters["threads"] = threads;
}
BENCHMARK(BM_ExtrapolateMacVelocity)
    ->Args({64, 1})->Args({64, 2})->Args({128, 1})->Args({128, 2})
    ->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(1.0);

/// One Poisson matvec y = A x in double (the CG matvec): bytes = 8 (x) + 4 (diag) + 8 (y) per cell.
void BM_PoissonMatvec(benchmark::State& state) {
  const int n = int(state.range(0)), threads = int(state.range(1));
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(threads));
  const SmokeScene s = makeScene(n);
  PoissonSystem sys;
  buildPoissonSystem(s.kind, s.bc, sys);
  Array3d x, y;
  x.resize(n, n, n, 0.0);
  y.resize(n, n, n, 0.0);
  for (std::size_t c = 0; c < x.size(); ++c) x.data[c] = sys.isFluid(c) ? double(c % 7) : 0.0;
  applyPoisson(sys, x.ptr(), y.ptr());
  const double triadBw = bench::measureTriadBandwidth();
  for (auto _ : state) {
    applyPoisson(sys, x.ptr(), y.ptr());
    benchmark::DoNotOptimize(y.ptr());
    benchmark::ClobberMemory();
  }
  const double bytes = 20.0 * double(sys.cellCount());
  state.SetBytesProcessed(int64_t(double(state.iterations()) * bytes));
  state.counters["ns_per_cell"] = benchmark::Counter(double(sys.cellCount()) * 1e-9,
                                                    benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  // Fraction of the triad bandwidth: (bytes / time) / triad, computed from the per-iteration rate.
  state.counters["triad_GBps"] = triadBw * 1e-9;
  state.counters["triad_fraction"] = benchmark::Counter(bytes / triadBw, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["threads"] = threads;
}
BENCHMARK(BM_PoissonMatvec)
    ->Args({128, 1})->Args({128, 2})->Args({256, 1})->Args({256, 2})
    ->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(1.0);

}  // namespace

BENCHMARK_MAIN();
