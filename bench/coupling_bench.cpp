// Solid-fluid coupling (paper section VIII; systems/coupling.cpp): one substep of a 128^3 smoke jet with
// the 20K-tetrahedron elastic torus, ten rigid ice cubes, or the draped cloth, with the coupling off, one
// way (the solids as moving boundaries) and two way (plus the variable-density coupling solve and the
// forces; for the cubes also with the coupling solve seeing them rigid, coupling_rigid_solve "rigid"),
// at 1 and 2 threads. Reports the substep's wall time, the coupled systems' share, the coupling
// solve's iterations, and the ratio to the uncoupled substep measured in the same run.
#include <benchmark/benchmark.h>

#include <map>
#include <string>

#include "engine/core/simulation.h"
#include "engine/scene/scene_json.h"

namespace {

mb::SceneDef load(const char* name) {
  return mb::loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/" + name + ".json");
}

// The scene's solids in a 1 m cube of n^3 cells of air with a smoke jet, one substep per frame (dt = 1/240 s).
mb::SceneDef coupledScene(int which, int n, mb::CouplingKind coupling) {
  mb::SceneDef s;
  if (which == 0) {
    s = load("elastic_torus");
  } else if (which == 1) {
    s = load("ice_stack");
    // Ten cubes: the stack of three and seven more standing on the table.
    const mb::SolidDef cube = s.solids.at(0);
    for (int i = 0; i < 7; ++i) {
      mb::SolidDef c = cube;
      c.name = "cube" + std::to_string(3 + i);
      c.shape.center += mb::Vec3d(-0.18 + 0.06 * i, 0.0, 0.12);
      s.solids.push_back(c);
    }
  } else {
    s = load("cloth_drape");
    // The scene's 1 m sheet in its 1.4 m box, scaled with the box to 1 m: 0.71 m. At 1 m it spanned this
    // box wall to wall and cut it in two halves joined at its edges (20 projection iterations against 7).
    for (mb::ShellDef& sh : s.shells) {
      sh.width /= 1.4;
      sh.height /= 1.4;
    }
  }
  s.fluid.size = mb::Vec3d(1, 1, 1);
  s.fluid.origin = mb::Vec3d(-0.5, 0.0, -0.5);
  s.fluid.resolution = n;
  s.fps = 240;
  s.maxDt = 1.0 / 240;
  s.cfl = 100;
  s.output.vdb = false;
  s.coupling = coupling;
  // A smoke jet rising through the solids, so that the uncoupled substep has a projection to do too.
  mb::SourceDef jet;
  jet.name = "jet";
  jet.kind = mb::SourceKind::Smoke;
  jet.shape.kind = mb::ShapeKind::Sphere;
  jet.shape.center = mb::Vec3d(0.0, 0.08, 0.0);
  jet.shape.radius = 0.06;
  jet.velocity = mb::Vec3d(0, 1.0, 0);
  jet.temperature = 500;
  s.sources.push_back(jet);
  return s;
}

// Coupling arguments: the CouplingKind values, and 4: two way with the rigid coupling solve.
const char* kCouplingNames[] = {"auto", "none", "one_way", "two_way", "two_way, rigid solve"};

// Wall seconds per substep of the uncoupled scene, per (scene, n, threads), from the runs before.
std::map<std::string, double>& uncoupled() {
  static std::map<std::string, double> m;
  return m;
}

void BM_CoupledSubstep(benchmark::State& state) {
  const int which = int(state.range(0)), n = int(state.range(1));
  const bool rigidSolve = state.range(2) == 4;
  const auto coupling = rigidSolve ? mb::CouplingKind::TwoWay : mb::CouplingKind(state.range(2));
  mb::SimulationOptions o;
  o.threads = int(state.range(3));
  mb::SceneDef scene = coupledScene(which, n, coupling);
  scene.couplingRigidVariational = rigidSolve;
  mb::Simulation sim(scene, o);
  for (int i = 0; i < 4; ++i) sim.stepFrame();  // the jet starts
  double wall = 0, coupled = 0, projection = 0, dynamics = 0;
  int frames = 0, iterations = 0, pressureIterations = 0;
  for (auto _ : state) {
    const mb::FrameReport r = sim.stepFrame();
    wall += r.wallSeconds;
    for (const auto& [name, s] : r.systemSeconds) {
      if (name == "rasterize_solids" || name == "coupling_pressure") coupled += s;
      else if (name == "projection") projection += s;
      else if (name == "solid_dynamics" || name == "cloth_dynamics") dynamics += s;
    }
    iterations = std::max(iterations, r.couplingIterations);
    pressureIterations = std::max(pressureIterations, r.pressureIterations);
    ++frames;
  }
  const std::string key = std::to_string(which) + "/" + std::to_string(n) + "/" + std::to_string(o.threads);
  const double perStep = wall / frames;
  if (coupling == mb::CouplingKind::None) uncoupled()[key] = perStep;
  state.counters["substep_ms"] = 1e3 * perStep;
  state.counters["coupling_systems_ms"] = 1e3 * coupled / frames;
  state.counters["coupling_iterations"] = iterations;
  state.counters["projection_ms"] = 1e3 * projection / frames;
  state.counters["dynamics_ms"] = 1e3 * dynamics / frames;
  state.counters["pressure_iterations"] = pressureIterations;
  if (auto it = uncoupled().find(key); it != uncoupled().end()) state.counters["vs_uncoupled"] = perStep / it->second;
  state.SetLabel(std::string(which == 0 ? "torus" : which == 1 ? "10 rigid cubes" : "cloth") + ", " +
                 kCouplingNames[state.range(2)]);
}

// Every scene: none, one way, two way (the cubes also with the rigid solve). The uncoupled run of each comes
// first so that the ratio is from the same process.
void args(benchmark::internal::Benchmark* b) {
  for (int threads : {1, 2})
    for (int which : {0, 1, 2})
      for (int c : {1, 2, 3, 4}) {
        if (which != 1 && c == 4) continue;
        b->Args({which, 128, c, threads});
      }
}
BENCHMARK(BM_CoupledSubstep)->Apply(args)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(5);

}  // namespace

BENCHMARK_MAIN();
