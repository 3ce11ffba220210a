// Whole-step benchmarks of the shipped scenes: the smoke plume, the fire burner and the dam break on an
// n^3 grid, at 1 and 2 threads. Reports the step's seconds, the share of each system, the pressure
// iterations and the peak resident memory per cell.
#include <benchmark/benchmark.h>
#include <tbb/task_arena.h>

#include <fstream>
#include <string>

#include "engine/core/simulation.h"
#include "engine/scene/scene_json.h"

namespace {

double peakRssBytes() {
  std::ifstream in("/proc/self/status");
  for (std::string line; std::getline(in, line);)
    if (line.rfind("VmHWM:", 0) == 0) return std::stod(line.substr(6)) * 1024.0;
  return 0;
}

// The plume scene in a cube of n^3 cells, with one substep per frame (dt = 1/48 s) so that each
// stepFrame() is one substep plus the per-frame state hash.
mb::SceneDef plume(int n, const char* sceneName, bool semiLagrangian = false) {
  mb::SceneDef s = mb::loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/" + sceneName + ".json");
  s.fluid.size = mb::Vec3d(1, 1, 1);
  s.fluid.resolution = n;
  for (auto& o : s.obstacles) o.shape.center.y() = 0.6;
  s.fps = 48;
  s.maxDt = 1.0 / 48;
  s.cfl = 100;
  if (semiLagrangian) s.fluid.advection = mb::AdvectionKind::SemiLagrangian;
  return s;
}

void runScene(benchmark::State& state, const char* sceneName, bool semiLagrangian = false) {
  const int n = static_cast<int>(state.range(0));
  const int threads = static_cast<int>(state.range(1));
  mb::SimulationOptions o;
  o.threads = threads;
  mb::Simulation sim(plume(n, sceneName, semiLagrangian), o);
  for (int i = 0; i < 3; ++i) sim.stepFrame();  // let the plume start moving
  double stepSeconds = 0, projSeconds = 0, advSeconds = 0, velSeconds = 0, frameSeconds = 0;
  int iterations = 0, frames = 0;
  for (auto _ : state) {
    const mb::FrameReport r = sim.stepFrame();
    double sum = 0;
    for (const auto& [name, s] : r.systemSeconds) {
      sum += s;
      if (name == "projection") projSeconds += s;
      if (name.rfind("advect", 0) == 0) advSeconds += s;
      if (name == "velocity") velSeconds += s;
    }
    stepSeconds += sum;
    frameSeconds += r.wallSeconds;
    iterations += r.pressureIterations;
    ++frames;
  }
  const double cells = double(n) * n * n;
  // step_s sums the systems' times (systems that run side by side count twice); frame_s is the wall time of
  // stepFrame(), which adds the per-frame state hash and statistics.
  state.counters["step_s"] = stepSeconds / frames;
  state.counters["frame_s"] = frameSeconds / frames;
  state.counters["projection_s"] = projSeconds / frames;
  state.counters["advection_s"] = advSeconds / frames;
  state.counters["velocity_s"] = velSeconds / frames;
  state.counters["ns_per_cell"] = stepSeconds / frames / cells * 1e9;
  state.counters["pressure_iters"] = double(iterations) / frames;
  state.counters["peak_bytes_per_cell"] = peakRssBytes() / cells;
}

void BM_SmokePlumeStep(benchmark::State& state) { runScene(state, "smoke_plume"); }
void BM_FireBurnerStep(benchmark::State& state) { runScene(state, "fire_burner"); }
/// The plume with semi-Lagrangian advection everywhere (scalars and node velocity): the cost of MacCormack.
void BM_SmokePlumeStepSL(benchmark::State& state) { runScene(state, "smoke_plume", true); }

// The dam break (scenes/dam_break.json) in a cube of n^3 cells: a column of 0.4 x 0.6 x 1 m in a 1 m box
// (Mantaflow's FLIP solver needs 2.1 s per 128^3 step with 3.8M particles). Each iteration is one frame;
// the counters are per substep: the systems' seconds, the particles and the peak memory.
void BM_DamBreakStep(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  mb::SceneDef s = mb::loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/dam_break.json");
  s.fluid.size = mb::Vec3d(1, 1, 1);
  s.fluid.resolution = n;
  s.liquid->shape->center = mb::Vec3d(0.0, 0.2, 0.5);
  s.liquid->shape->halfExtents = mb::Vec3d(0.4, 0.4, 0.7);
  mb::SimulationOptions o;
  o.threads = static_cast<int>(state.range(1));
  mb::Simulation sim(s, o);
  for (int i = 0; i < 2; ++i) sim.stepFrame();  // the column starts to fall
  double seconds = 0, pls = 0, projection = 0;
  int substeps = 0;
  std::size_t particles = 0;
  for (auto _ : state) {
    const mb::FrameReport r = sim.stepFrame();
    for (const auto& [name, sec] : r.systemSeconds) {
      seconds += sec;
      if (name == "advect_liquid" || name == "particle_level_set") pls += sec;
      if (name == "projection") projection += sec;
    }
    substeps += r.substeps;
    particles = r.positiveParticles + r.negativeParticles;
  }
  state.counters["step_s"] = seconds / substeps;
  state.counters["level_set_and_particles_s"] = pls / substeps;
  state.counters["projection_s"] = projection / substeps;
  state.counters["particles"] = double(particles);
  state.counters["peak_MB"] = peakRssBytes() / 1e6;
}

}  // namespace

BENCHMARK(BM_DamBreakStep)->ArgsProduct({{64, 128}, {1, 2}})->Unit(benchmark::kMillisecond)->Iterations(2)->UseRealTime();
BENCHMARK(BM_SmokePlumeStep)->ArgsProduct({{64, 128}, {1, 2}})->Unit(benchmark::kMillisecond)->Iterations(5)->UseRealTime();
BENCHMARK(BM_SmokePlumeStepSL)->ArgsProduct({{128}, {1, 2}})->Unit(benchmark::kMillisecond)->Iterations(5)->UseRealTime();
BENCHMARK(BM_FireBurnerStep)->ArgsProduct({{64}, {1, 2}})->Unit(benchmark::kMillisecond)->Iterations(5)->UseRealTime();
BENCHMARK_MAIN();
