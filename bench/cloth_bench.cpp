// Cloth step benchmark (issue 5): a sheet of 13K and 37K BCS triangles falling onto a sphere, one
// full stepCloth (implicit membrane + bending solve, obstacle contact, proximity repulsion, continuous
// self-collision) per iteration, at 1 and 2 threads; without self-collision for the ratio.
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>

#include <cmath>

#include "engine/dynamics/cloth.h"

namespace {

using namespace mb;

// n x n squares, 4 triangles each: n = 57 -> 13K triangles, n = 96 -> 37K.
ClothBody sheet(int n) {
  std::vector<Vec3d> x;
  std::vector<std::array<int, 3>> tris;
  const double h = 1.0 / n;
  auto corner = [n](int i, int j) { return j * (n + 1) + i; };
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) x.push_back(Vec3d(-0.5 + h * i, 0.34, -0.5 + h * j));
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const int c = int(x.size());
      x.push_back(Vec3d(-0.5 + h * (i + 0.5), 0.34, -0.5 + h * (j + 0.5)));
      const int a = corner(i, j), b = corner(i + 1, j), d = corner(i + 1, j + 1), e = corner(i, j + 1);
      tris.push_back({a, b, c});
      tris.push_back({b, d, c});
      tris.push_back({d, e, c});
      tris.push_back({e, a, c});
    }
  return makeClothBody(x, tris, 0.2);
}

void BM_ClothStep(benchmark::State& state) {
  const int n = int(state.range(0)), threads = int(state.range(1));
  const bool self = state.range(2) != 0;
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
  ClothBody b = sheet(n);
  ClothParams p;
  p.stretchStiffness = 500;
  p.bendingStiffness = 2e-5;
  p.massDamping = 0.5;
  // A loose solve, as is usual for cloth (Baraff and Witkin 1998): the step's accuracy is bounded
  // by the linearisation anyway, and block-Jacobi CG needs ~190 iterations for 1e-4 at 37K.
  p.cgTolerance = 1e-3;
  p.collision.thickness = 0.003;
  p.collision.obstacleThickness = 0.003;
  p.collision.selfCollision = self;
  ShapeDef sphere;
  sphere.radius = 0.3;
  const std::vector<ShapeDef> obstacles{sphere};
  ClothWorkspace ws;
  const double dt = 1.0 / 240;
  // Warm up into contact so the timed steps see folds touching the sphere and themselves.
  for (int i = 0; i < 60; ++i) stepCloth(b, p, obstacles, dt, ws);
  long cg = 0, pairs = 0, steps = 0;
  for (auto _ : state) {
    const ClothStepStats st = stepCloth(b, p, obstacles, dt, ws);
    cg += st.cgIterations;
    pairs += st.collision.proximityPairs;
    ++steps;
  }
  state.counters["triangles"] = double(b.tris.size());
  state.counters["cg_iters"] = double(cg) / double(std::max(steps, 1L));
  state.counters["prox_pairs"] = double(pairs) / double(std::max(steps, 1L));
  state.counters["us_per_tri"] = benchmark::Counter(double(b.tris.size()),
      benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}

}  // namespace

BENCHMARK(BM_ClothStep)
    ->ArgsProduct({{57, 96}, {1, 2}, {0, 1}})
    ->ArgNames({"n", "threads", "self"})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

BENCHMARK_MAIN();
