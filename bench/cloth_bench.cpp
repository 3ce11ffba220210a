// Cloth step benchmark (issue 5): a sheet of 13K and 37K BCS triangles falling onto a sphere, one
// full stepCloth (implicit membrane + bending solve, obstacle contact, proximity repulsion, continuous
// self-collision) per iteration, at 1 and 2 threads; without self-collision for the ratio. Counters:
// CG iterations, proximity pairs and CCD passes per step, fail-safe stops, and the fraction of the step
// spent assembling, in CG and in the collision passes.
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
  long cg = 0, pairs = 0, candidates = 0, flat = 0, steps = 0, passes = 0, failsafe = 0;
  double assembly = 0, solve = 0, collision = 0;
  for (auto _ : state) {
    const ClothStepStats st = stepCloth(b, p, obstacles, dt, ws);
    cg += st.cgIterations;
    pairs += st.collision.proximityPairs;
    candidates += st.collision.candidatePairs;
    flat += st.collision.flatNodes;
    passes += st.collision.ccdPasses;
    failsafe += st.collision.failsafeStop;
    assembly += st.assemblySeconds;
    solve += st.solveSeconds;
    collision += st.collisionSeconds;
    ++steps;
  }
  const double perStep = 1.0 / double(std::max(steps, 1L)), total = assembly + solve + collision;
  state.counters["triangles"] = double(b.tris.size());
  state.counters["cg_iters"] = double(cg) * perStep;
  state.counters["prox_pairs"] = double(pairs) * perStep;
  state.counters["ccd_passes"] = double(passes) * perStep;
  // Broad-phase candidates and the flat patches (normal cones) whose self tests were skipped.
  state.counters["candidates"] = double(candidates) * perStep;
  state.counters["flat_nodes"] = double(flat) * perStep;
  // Fail-safe stops lose a step of motion; a count above zero means the impact zones did not converge.
  state.counters["failsafe"] = double(failsafe);
  // The phases as fractions of the step (ratios stay meaningful on a loaded machine).
  state.counters["f_assembly"] = total > 0 ? assembly / total : 0.0;
  state.counters["f_cg"] = total > 0 ? solve / total : 0.0;
  state.counters["f_collide"] = total > 0 ? collision / total : 0.0;
  state.counters["us_per_tri"] = benchmark::Counter(double(b.tris.size()),
      benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}

}  // namespace

BENCHMARK(BM_ClothStep)
    ->ArgsProduct({{57, 96}, {1, 2}, {0, 1}})
    ->ArgNames({"n", "threads", "self"})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(30)  // the same 30 steps at every thread count: the cost depends on the folds reached
    ->UseRealTime();

BENCHMARK_MAIN();
