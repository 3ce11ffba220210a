// Particle level set costs at 64^3 (a sphere of radius 20 cells, 64 particles per band cell): RK3
// advection, error correction, radius adjustment and reseeding per particle and per band cell per
// substep, and the whole substep (advect, correct, adjust radii) per band cell. The ratio of
// BM_ParticleAdvection to BM_ParticleAdvectionReference (the per-component trilinear RK3 the engine had
// before) is the gain of the shared, batched stencils. Thread count: the benchmark argument.
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>

#include <cmath>

#include "engine/core/parallel.h"

#include "engine/grid/interpolate.h"
#include "engine/particles/particle_level_set.h"

namespace mb {
namespace {

struct Setup {
  GridShape g;
  Array3f phi, u, v, w;
  ParticleLevelSetOptions opt;
  ParticleWorkspace ws;
  ParticleSet ps;
  std::size_t bandCells = 0;

  Setup() {
    g.nx = g.ny = g.nz = 64;
    g.dx = 1.0 / 64;
    phi.resize(64, 64, 64);
    const Vec3d c(0.5, 0.5, 0.5);
    for (int k = 0; k < 64; ++k)
      for (int j = 0; j < 64; ++j)
        for (int i = 0; i < 64; ++i) phi(i, j, k) = float((g.cellCenter(i, j, k) - c).norm() - 20.0 / 64);
    for (float p : phi.data) bandCells += std::abs(p) < 3 * g.dx;
    // A swirl about z plus a shear: about half a cell per substep at dt = 0.005.
    u.resize(65, 64, 64); v.resize(64, 65, 64); w.resize(64, 64, 65);
    for (int k = 0; k < 64; ++k)
      for (int j = 0; j < 64; ++j)
        for (int i = 0; i <= 64; ++i) u(i, j, k) = float(-((j + 0.5) / 64 - 0.5));
    for (int k = 0; k < 64; ++k)
      for (int j = 0; j <= 64; ++j)
        for (int i = 0; i < 64; ++i) v(i, j, k) = float((i + 0.5) / 64 - 0.5);
    for (int k = 0; k <= 64; ++k)
      for (int j = 0; j < 64; ++j)
        for (int i = 0; i < 64; ++i) w(i, j, k) = float(0.3 * ((i + 0.5) / 64 - 0.5));
    seedParticles(g, phi, opt, ps, ws);
  }
};

constexpr double kDt = 0.005;

void BM_ParticleAdvection(benchmark::State& st) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, int(st.range(0)));
  Setup s;
  double dt = kDt;
  for (auto _ : st) {
    advectParticles(s.g, s.u, s.v, s.w, dt, s.ps);
    dt = -dt;  // back and forth, so the particles stay near the sphere
  }
  st.counters["ns_per_particle"] =
      benchmark::Counter(double(s.ps.size()) * 1e-9, benchmark::Counter::kIsIterationInvariantRate |
                                                        benchmark::Counter::kInvert);
  st.counters["particles"] = double(s.ps.size());
  st.counters["us_per_band_cell"] =
      benchmark::Counter(double(s.bandCells) * 1e-6, benchmark::Counter::kIsIterationInvariantRate |
                                                        benchmark::Counter::kInvert);
}

/// The straightforward RK3 the engine had before (three independent trilinear stencils per stage, via
/// sampleIndex on each face grid): the reference the shared-stencil advectParticles is measured against.
void advectReference(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                     ParticleSet& ps) {
  const SampleLayout lu = SampleLayout::xFaces(u), lv = SampleLayout::yFaces(v), lw = SampleLayout::zFaces(w);
  const float ox = float(g.origin.x()), oy = float(g.origin.y()), oz = float(g.origin.z());
  const float invDx = float(1.0 / g.dx), dx = float(g.dx), c = float(dt / g.dx);
  auto vel = [&](const Vec3f& X) {
    return Vec3f(c * sampleIndex(u, lu, X.x(), X.y(), X.z()), c * sampleIndex(v, lv, X.x(), X.y(), X.z()),
                 c * sampleIndex(w, lw, X.x(), X.y(), X.z()));
  };
  parallelBlocks(ps.size(), 4096, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t p = lo; p < hi; ++p) {
      const Vec3f X((ps.position[p].x() - ox) * invDx, (ps.position[p].y() - oy) * invDx,
                    (ps.position[p].z() - oz) * invDx);
      const Vec3f X1 = X + vel(X);
      const Vec3f X2 = 0.75f * X + 0.25f * (X1 + vel(X1));
      const Vec3f X3 = (1.f / 3.f) * X + (2.f / 3.f) * (X2 + vel(X2));
      ps.position[p] = Vec3f(ox + dx * X3.x(), oy + dx * X3.y(), oz + dx * X3.z());
    }
  });
}

void BM_ParticleAdvectionReference(benchmark::State& st) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, int(st.range(0)));
  Setup s;
  double dt = kDt;
  for (auto _ : st) {
    advectReference(s.g, s.u, s.v, s.w, dt, s.ps);
    dt = -dt;
  }
  st.counters["ns_per_particle"] =
      benchmark::Counter(double(s.ps.size()) * 1e-9, benchmark::Counter::kIsIterationInvariantRate |
                                                        benchmark::Counter::kInvert);
}

void BM_ParticleCorrection(benchmark::State& st) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, int(st.range(0)));
  Setup s;
  // The level set shrunk by a cell: the negative particles near the old surface have escaped.
  Array3f shrunk = s.phi;
  for (float& p : shrunk.data) p += float(s.g.dx);
  Array3f phi;
  std::size_t escaped = 0;
  for (auto _ : st) {
    st.PauseTiming();
    phi = shrunk;
    st.ResumeTiming();
    escaped = correctLevelSet(s.g, s.opt, s.ps, phi, s.ws);
  }
  st.counters["ns_per_particle"] =
      benchmark::Counter(double(s.ps.size()) * 1e-9, benchmark::Counter::kIsIterationInvariantRate |
                                                        benchmark::Counter::kInvert);
  st.counters["escaped"] = double(escaped);
  st.counters["us_per_band_cell"] =
      benchmark::Counter(double(s.bandCells) * 1e-6, benchmark::Counter::kIsIterationInvariantRate |
                                                        benchmark::Counter::kInvert);
}

void BM_ParticleAdjustRadii(benchmark::State& st) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, int(st.range(0)));
  Setup s;
  for (auto _ : st) adjustParticleRadii(s.g, s.phi, s.opt, s.ps);
  st.counters["ns_per_particle"] =
      benchmark::Counter(double(s.ps.size()) * 1e-9, benchmark::Counter::kIsIterationInvariantRate |
                                                        benchmark::Counter::kInvert);
  st.counters["us_per_band_cell"] =
      benchmark::Counter(double(s.bandCells) * 1e-6, benchmark::Counter::kIsIterationInvariantRate |
                                                        benchmark::Counter::kInvert);
}

void BM_ParticleSubstep(benchmark::State& st) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, int(st.range(0)));
  Setup s;
  double dt = kDt;
  for (auto _ : st) {
    advectParticles(s.g, s.u, s.v, s.w, dt, s.ps);
    dt = -dt;  // back and forth over the fixed level set, so the escapes stay representative
    correctLevelSet(s.g, s.opt, s.ps, s.phi, s.ws);
    adjustParticleRadii(s.g, s.phi, s.opt, s.ps);
  }
  st.counters["us_per_band_cell"] =
      benchmark::Counter(double(s.bandCells) * 1e-6, benchmark::Counter::kIsIterationInvariantRate |
                                                        benchmark::Counter::kInvert);
  st.counters["band_cells"] = double(s.bandCells);
}

void BM_ParticleReseed(benchmark::State& st) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, int(st.range(0)));
  Setup s;
  std::uint64_t gen = 1;
  for (auto _ : st) reseedParticles(s.g, s.phi, s.opt, gen++, s.ps, s.ws);
  st.counters["us_per_band_cell"] =
      benchmark::Counter(double(s.bandCells) * 1e-6, benchmark::Counter::kIsIterationInvariantRate |
                                                        benchmark::Counter::kInvert);
}

BENCHMARK(BM_ParticleAdvection)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ParticleAdvectionReference)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ParticleCorrection)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ParticleAdjustRadii)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ParticleSubstep)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ParticleReseed)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace mb

BENCHMARK_MAIN();
