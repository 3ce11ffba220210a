// Solid dynamics (issue 5): one backward Euler FEM step of an elastic torus (22K and 160K tetrahedra,
// CG against CHOLMOD, 1 and 2 threads) and one rigid-body step of 10 ice cubes piled on the ground.
// Counters give tetrahedra, CG iterations and microseconds per tetrahedron, so runs on different
// machines compare by ratio (CG / CHOLMOD, 2 threads / 1 thread) as well as by absolute time.
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>

#include <map>
#include <memory>
#include <string>

#include "engine/core/simulation.h"
#include "engine/dynamics/fem.h"
#include "engine/dynamics/rigid.h"
#include "engine/levelset/shape.h"
#include "engine/mesh/tet_mesh.h"
#include "engine/scene/scene_json.h"

namespace mb {
namespace {

// Meshes of the torus of the paper's Fig. 7 scale (R = 0.3, r = 0.1 m, lying flat): h0 = 0.035 m
// unrefined gives 21K tetrahedra; h0 = 0.0323 with one red-green level gives about 160K.
const FemBody& torusBody(int which) {
  static std::map<int, std::unique_ptr<FemBody>> cache;
  auto& slot = cache[which];
  if (!slot) {
    ShapeDef s;
    s.kind = ShapeKind::Torus;
    s.axis = Vec3d::UnitY();
    s.radius = 0.3;
    s.minorRadius = 0.1;
    s.center = Vec3d(0, 0.2, 0);
    Vec3d lo, hi;
    shapeBounds(s, lo, hi);
    const BccLattice lat = which == 0 ? bccLatticeAround(lo, hi, 0.035, 0, 1) : bccLatticeAround(lo, hi, 0.0323, 1, 1);
    const TetMesh mesh = buildTetMesh(lat, [&](const Vec3d& x) { return signedDistance(s, x); });
    FemMaterial mat;
    mat.youngsModulus = 1e5;
    mat.stiffnessDamping = 0.002;
    slot = std::make_unique<FemBody>(makeFemBody(mesh, mat));
    // A deformed, moving state: squashed, twisted, spinning, about to touch the ground.
    for (std::size_t i = 0; i < slot->x.size(); ++i) {
      const Vec3d X = slot->restX[i] - Vec3d(0, 0.2, 0);
      const Eigen::Matrix3d R = Eigen::AngleAxisd(0.8 * X.x(), Vec3d::UnitY()).toRotationMatrix();
      slot->x[i] = R * Vec3d(1.05 * X.x(), 0.9 * X.y(), X.z()) + Vec3d(0, 0.1, 0);
      slot->v[i] = Vec3d(-X.z(), -2.0, X.x());
    }
    // Converged element rotations, as a running simulation has them from its last step (warm start).
    FemWorkspace ws;
    std::vector<Vec3d> f;
    computeElasticForces(*slot, f, ws, 50);
  }
  return *slot;
}

void BM_FemStep(benchmark::State& state) {
  const int which = int(state.range(0));
  const auto solver = state.range(1) == 0 ? FemLinearSolver::ConjugateGradient : FemLinearSolver::Cholmod;
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(state.range(2)));
  const FemBody& start = torusBody(which);
  FemBody b = start;
  FemWorkspace ws;
  FemParams p;
  p.solver = solver;
  const std::vector<KinematicObject> ground = {groundPlane(0.0)};
  long cgIterations = 0;
  // One untimed step first: CHOLMOD analyses the pattern there once (the ordering and symbolic
  // factorization); the timed steps refactor numerically, as every later step of a run does.
  stepFem(b, p, ground, 1.0 / 240, ws);
  for (auto _ : state) {
    state.PauseTiming();
    b.x = start.x;
    b.v = start.v;
    b.rotation = start.rotation;
    state.ResumeTiming();
    const FemStepStats st = stepFem(b, p, ground, 1.0 / 240, ws);
    cgIterations += st.cgIterations;
    benchmark::DoNotOptimize(b.x.data());
  }
  state.counters["tets"] = double(start.tetCount());
  state.counters["threads"] = double(state.range(2));
  state.counters["cg_iterations"] = benchmark::Counter(double(cgIterations), benchmark::Counter::kAvgIterations);
  state.counters["tets_per_s"] = benchmark::Counter(double(start.tetCount()), benchmark::Counter::kIsIterationInvariantRate);
}
// Args: mesh (0 = 22K, 1 = 160K), solver (0 = CG, 1 = CHOLMOD), threads.
BENCHMARK(BM_FemStep)->ArgsProduct({{0}, {0, 1}, {1, 2}})->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(1.0);
BENCHMARK(BM_FemStep)->ArgsProduct({{1}, {0, 1}, {1, 2}})->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);

// An ice cube of edge 3 cm, faces split 6 x 6, with a grid level set of 2 mm cells (what a cube built
// from its embedded surface carries).
void addIceCube(RigidBodies& B, const Vec3d& at, double angle) {
  const double h = 0.015;
  const int n = 6;
  std::vector<Vec3d> v;
  std::vector<std::array<int, 3>> t;
  std::map<std::array<long, 3>, int> ids;
  auto vertex = [&](const Vec3d& p) {
    const std::array<long, 3> key = {std::lround(p.x() * 1e9), std::lround(p.y() * 1e9), std::lround(p.z() * 1e9)};
    const auto it = ids.find(key);
    if (it != ids.end()) return it->second;
    v.push_back(p);
    return ids[key] = int(v.size()) - 1;
  };
  for (int axis = 0; axis < 3; ++axis)
    for (int side = -1; side <= 1; side += 2) {
      const int u = (axis + 1) % 3, w = (axis + 2) % 3;
      auto at2 = [&](int i, int j) {
        Vec3d p;
        p[axis] = side * h;
        p[u] = h * (-1 + 2.0 * i / n);
        p[w] = h * (-1 + 2.0 * j / n);
        return vertex(p);
      };
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) {
          std::array<int, 3> t1 = {at2(i, j), at2(i + 1, j), at2(i + 1, j + 1)};
          std::array<int, 3> t2 = {at2(i, j), at2(i + 1, j + 1), at2(i, j + 1)};
          for (auto* tr : {&t1, &t2}) {
            const Vec3d nrm = (v[(*tr)[1]] - v[(*tr)[0]]).cross(v[(*tr)[2]] - v[(*tr)[0]]);
            if (nrm.dot(v[(*tr)[0]]) < 0) std::swap((*tr)[1], (*tr)[2]);
            t.push_back(*tr);
          }
        }
    }
  RigidSdf sdf;
  sdf.analytic = false;
  const double dx = 0.002;
  sdf.grid.dx = dx;
  sdf.grid.origin = Vec3d::Constant(-h - 4 * dx);
  sdf.grid.nx = sdf.grid.ny = sdf.grid.nz = int(std::ceil(2 * (h + 4 * dx) / dx));
  sdf.phi.resize(sdf.grid.nx, sdf.grid.ny, sdf.grid.nz);
  ShapeDef box;
  box.kind = ShapeKind::Box;
  box.center.setZero();
  box.halfExtents = Vec3d::Constant(h);
  for (int k = 0; k < sdf.grid.nz; ++k)
    for (int j = 0; j < sdf.grid.ny; ++j)
      for (int i = 0; i < sdf.grid.nx; ++i)
        sdf.phi(i, j, k) = float(signedDistance(box, sdf.grid.cellCenter(i, j, k)));
  addRigidBody(B, v, t, sdf, 917, 0.5, 0.2, Eigen::Quaterniond(Eigen::AngleAxisd(angle, Vec3d(1, 2, 3).normalized())), at);
}

void BM_RigidIceCubes(benchmark::State& state) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(state.range(0)));
  RigidBodies B;
  for (int i = 0; i < 10; ++i)
    addIceCube(B, Vec3d(0.012 * (i % 3), 0.03 + 0.045 * i, 0.01 * (i % 2)), 0.3 * i);
  RigidWorkspace ws;
  RigidParams p;
  const std::vector<KinematicObject> ground = {groundPlane(0.0)};
  const double dt = 1.0 / 240;
  int step = 0;
  // Let them fall into a pile first: the timed steps are the contact-heavy resting phase.
  for (; step < 240; ++step) { p.time = step * dt; stepRigidBodies(B, p, ground, dt, ws); }
  long contacts = 0;
  for (auto _ : state) {
    p.time = step++ * dt;
    contacts += stepRigidBodies(B, p, ground, dt, ws).contacts;
  }
  state.counters["threads"] = double(state.range(0));
  state.counters["contacts"] = benchmark::Counter(double(contacts), benchmark::Counter::kAvgIterations);
}
BENCHMARK(BM_RigidIceCubes)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

// The shipped dynamics scenes through the engine: the dynamics system's time per substep (the fluid of
// these scenes is a token 8-cell grid). The torus's FEM step differs from BM_FemStep's: three Newton
// iterations and contact at every embedded surface vertex with static friction in the solve.
void BM_DynamicsScene(benchmark::State& state) {
  static const char* names[] = {"elastic_torus", "cloth_drape", "ice_stack", "pinned_sheet"};
  const char* name = names[state.range(0)];
  SceneDef s = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/" + name + ".json");
  SimulationOptions o;
  o.threads = int(state.range(1));
  Simulation sim(s, o);
  for (int i = 0; i < 6; ++i) sim.stepFrame();  // past the first contact
  double seconds = 0;
  int substeps = 0;
  std::size_t elements = 0;
  for (auto _ : state) {
    const FrameReport r = sim.stepFrame();
    for (const auto& [sys, sec] : r.systemSeconds)
      if (sys == "solid_dynamics" || sys == "cloth_dynamics") seconds += sec;
    substeps += r.substeps;
    elements = 0;
    for (const auto& so : r.solids) elements += so.elements;
  }
  state.SetLabel(name);
  state.counters["dynamics_ms_per_substep"] = 1e3 * seconds / substeps;
  state.counters["elements"] = double(elements);
}
BENCHMARK(BM_DynamicsScene)->ArgsProduct({{0, 1, 2, 3}, {1, 2}})->Unit(benchmark::kMillisecond)->Iterations(4)->UseRealTime();

}  // namespace
}  // namespace mb

BENCHMARK_MAIN();
