// The pressure projection on a typical smoke domain (Walls on five sides, Open top, a Solid sphere, a
// random divergent field) at 64^3, 128^3, 256^3 and 1 / 2 threads; and the Poisson matvec against the
// triad bandwidth of bench/triad.h. The free-surface projection (ghost fluid) of a dam break in a closed tank
// at 64^3 and 128^3: iterations, time per projection with the hierarchy reused (a new phi with the same
// Fluid/Air pattern only rewrites the finest diagonal), and the setup a new pattern costs; and the extension
// of the MAC velocity into the air that follows it (extrapolateMacVelocity, band 3 cells). MgpcgSolver::setup()
// for a new Fluid/Air pattern (what a liquid pays every substep) as a ratio to one solve, and the coarsest
// level's factorization by CHOLMOD against a dense Cholesky. The variable-density MGPCG of solid-fluid coupling
// (face weights, a solid sphere of density 1 or 917 in water) at 64^3 and 128^3.
#include "bench/triad.h"
#include "engine/fluid/projection.h"
#include "engine/levelset/extrapolate.h"
#include "engine/solve/cholmod_solver.h"
#include "engine/solve/mgpcg.h"
#include "engine/solve/poisson.h"

#include <Eigen/Dense>
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <chrono>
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

/// MgpcgSolver::setup() for a new Fluid/Air pattern, as a liquid needs at every substep: the dam break
/// alternates between two liquid heights one cell apart, so every setup sees a pattern other than the last
/// one (the solver's buffers are already sized: the steady state of a simulation). Reports the time of one
/// solve of the same system, and setup / solve, the ratio that has to stay small.
void BM_MgpcgSetupNewPattern(benchmark::State& state) {
  const int n = int(state.range(0)), threads = int(state.range(1));
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(threads));
  const DamBreakScene s = makeDamBreak(n);
  Array3f phiB = s.phi;
  for (float& x : phiB.data) x += float(s.g.dx);  // the same block, one cell lower
  Array3u8 kindA, kindB;
  liquidCellKinds(s.phi, nullptr, kindA);
  liquidCellKinds(phiB, nullptr, kindB);
  MgpcgSolver mg;
  const auto c0 = std::chrono::steady_clock::now();
  mg.setup(kindB, s.bc, {}, &phiB);  // the first setup allocates (and page-faults) every buffer
  const double coldS = std::chrono::duration<double>(std::chrono::steady_clock::now() - c0).count();
  // One solve of a random right-hand side on pattern A, timed once outside the loop (for the ratio).
  mg.setup(kindA, s.bc, {}, &s.phi);
  Array3d b, x;
  b.resize(n, n, n, 0.0);
  std::mt19937 gen(11);
  std::uniform_real_distribution<double> d(-1.0, 1.0);
  for (std::size_t c = 0; c < b.size(); ++c) b.data[c] = kindA.data[c] == std::uint8_t(CellKind::Fluid) ? d(gen) : 0.0;
  mg.solve(b, x);  // warm
  const auto t0 = std::chrono::steady_clock::now();
  const MgpcgStats st = mg.solve(b, x);
  const double solveS = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  bool a = false;
  double setupS = 0.0;
  for (auto _ : state) {
    const auto s0 = std::chrono::steady_clock::now();
    if (a) mg.setup(kindA, s.bc, {}, &s.phi);
    else mg.setup(kindB, s.bc, {}, &phiB);
    setupS += std::chrono::duration<double>(std::chrono::steady_clock::now() - s0).count();
    a = !a;
  }
  state.counters["cold_setup_ms"] = coldS * 1e3;
  state.counters["coarse_factorizations"] = mg.coarseFactorizations();
  state.counters["solve_ms"] = solveS * 1e3;
  state.counters["solve_iterations"] = st.iterations;
  state.counters["setup_over_solve"] = setupS / double(std::max<std::int64_t>(state.iterations(), 1)) / solveS;
  state.counters["levels"] = mg.levelCount();
  state.counters["threads"] = threads;
}
BENCHMARK(BM_MgpcgSetupNewPattern)
    ->Args({64, 1})->Args({64, 2})->Args({128, 1})->Args({128, 2})
    ->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(1.0);

/// The coarsest level's exact solve: the MGPCG hierarchy of a 128^3 dam break ends at 8^3 = 512 cells. Its
/// factorization by CHOLMOD (simplicial, AMD ordering: what setup() does when that pattern changes) against
/// a dense Cholesky (Eigen LLT) of the same matrix; and one solve with each (once per V-cycle).
/// range(0) = 0: CHOLMOD, 1: dense; range(1) = 0: the dam break's coarsest level, 1: a smoke domain's.
void BM_CoarsestFactor(benchmark::State& state) {
  const bool dense = state.range(0) == 1;
  const int n = 8;
  PoissonSystem sys;
  if (state.range(1) == 0) {  // the dam break's coarsest level: few unknowns
    const DamBreakScene s = makeDamBreak(n);
    Array3u8 kind;
    liquidCellKinds(s.phi, nullptr, kind);
    buildPoissonSystem(kind, s.bc, sys);
  } else {  // a smoke domain's (or a full tank's): nearly all 512 cells are unknowns
    const SmokeScene s = makeScene(n);
    buildPoissonSystem(s.kind, s.bc, sys);
  }
  std::vector<SparseEntry> entries;
  std::vector<std::size_t> cells;
  assemblePoissonMatrix(sys, entries, cells);
  const int m = int(cells.size());
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(m, m);
  for (const SparseEntry& e : entries) { a(e.row, e.col) += e.value; if (e.row != e.col) a(e.col, e.row) += e.value; }
  std::vector<double> rhs(std::size_t(m), 1.0), sol(std::size_t(m), 0.0);
  CholmodSolver chol;
  Eigen::LLT<Eigen::MatrixXd> llt;
  for (auto _ : state) {
    if (dense) { llt.compute(a); benchmark::DoNotOptimize(llt.matrixLLT().data()); }
    else { chol.factor(m, entries); }
  }
  const int reps = 200;
  const auto t0 = std::chrono::steady_clock::now();
  for (int r = 0; r < reps; ++r) {
    if (dense) {
      Eigen::Map<Eigen::VectorXd>(sol.data(), m) = llt.solve(Eigen::Map<const Eigen::VectorXd>(rhs.data(), m));
    } else {
      chol.solve(rhs.data(), sol.data());
    }
    benchmark::DoNotOptimize(sol.data());
  }
  state.counters["solve_us"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / reps * 1e6;
  state.counters["unknowns"] = m;
}
BENCHMARK(BM_CoarsestFactor)->Args({0, 0})->Args({1, 0})->Args({0, 1})->Args({1, 1})->Unit(benchmark::kMicrosecond)->UseRealTime()->MinTime(0.5);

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

/// The variable-density Poisson solve of two-way solid-fluid coupling (the paper's section VIII): a box of
/// water (density 1000; Walls, Open top), every cell an unknown, a solid sphere of radius 0.2 L at the centre
/// of density 1 (range(1) = 0: a 1:1000 jump) or 917 (range(1) = 1: ice); face weights rho_water / rho_f.
/// A random right-hand side (work at every scale), MGPCG to 1e-6. Reports the iterations and the time of one
/// solve (the setup, once per weight pattern, as a counter).
void BM_VariableDensityMgpcg(benchmark::State& state) {
  const int n = int(state.range(0)), threads = int(state.range(2));
  const double rhoSolid = state.range(1) == 0 ? 1.0 : 917.0, rhoFluid = 1000.0;
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(threads));
  Array3u8 kind;
  kind.resize(n, n, n, std::uint8_t(CellKind::Fluid));
  DomainBoundary bc;
  bc.fill(BoundaryKind::Wall);
  bc[int(Side::YMax)] = BoundaryKind::Open;
  FaceWeights w;
  w.x.resize(n + 1, n, n, 1.0f);
  w.y.resize(n, n + 1, n, 1.0f);
  w.z.resize(n, n, n + 1, 1.0f);
  const double r = 0.2 * n;
  const float inside = float(rhoFluid / rhoSolid);
  auto mark = [&](Array3f& a, double ox, double oy, double oz) {
    for (int k = 0; k < a.nz; ++k)
      for (int j = 0; j < a.ny; ++j)
        for (int i = 0; i < a.nx; ++i) {
          const double x = i + ox - n / 2.0, y = j + oy - n / 2.0, z = k + oz - n / 2.0;
          if (x * x + y * y + z * z < r * r) a(i, j, k) = inside;
        }
  };
  mark(w.x, 0.0, 0.5, 0.5);
  mark(w.y, 0.5, 0.0, 0.5);
  mark(w.z, 0.5, 0.5, 0.0);
  MgpcgSolver mg;
  mg.setup(kind, bc, {}, nullptr, kGhostFluidThetaMin, &w);  // cold: allocates
  const auto s0 = std::chrono::steady_clock::now();
  mg.setup(kind, bc, {}, nullptr, kGhostFluidThetaMin, &w);  // warm: what a new weight pattern costs
  const double setupS = std::chrono::duration<double>(std::chrono::steady_clock::now() - s0).count();
  Array3d b, x;
  b.resize(n, n, n, 0.0);
  std::mt19937 gen(5);
  std::uniform_real_distribution<double> d(-1.0, 1.0);
  for (double& v : b.data) v = d(gen);
  MgpcgStats st = mg.solve(b, x);  // warm
  for (auto _ : state) {
    st = mg.solve(b, x);
    benchmark::DoNotOptimize(x.ptr());
  }
  state.counters["iterations"] = st.iterations;
  state.counters["rel_residual"] = st.relativeResidual;
  state.counters["setup_ms"] = setupS * 1e3;
  state.counters["ns_per_cell_iter"] = benchmark::Counter(double(kind.size()) * st.iterations * 1e-9,
                                                         benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  state.counters["threads"] = threads;
}
BENCHMARK(BM_VariableDensityMgpcg)
    ->Args({64, 0, 1})->Args({64, 0, 2})->Args({64, 1, 1})->Args({64, 1, 2})
    ->Args({128, 0, 1})->Args({128, 0, 2})->Args({128, 1, 1})->Args({128, 1, 2})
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
