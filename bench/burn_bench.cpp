// Burning sheets at the paper's resolutions (issue 13): scenes/paper/burning_pinned_sheet_paper.json (Fig. 1, a
// cloth sheet on 121 x 193 x 121 cells) and scenes/paper/burning_prescored_sheet_paper.json (Fig. 12, 121 x 193 x
// 85), with a disc of the sheet lit at t = 0 so the timed frames burn from the start. Reports seconds per
// frame (wall), the burning systems' share (shell_burn + shell_fuel), the largest systems, the triangles,
// the substeps and the most MGPCG iterations of a substep's projection and coupling solve. The paper: 5-15
// minutes per frame; the target: 10 s on 2 threads.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <map>
#include <string>
#include <vector>

#include "engine/core/simulation.h"
#include "engine/scene/scene_json.h"

namespace {

mb::SceneDef paperSize(const char* name) {
  mb::SceneDef s = mb::loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/" + name + ".json");
  s.output.vdb = false;
  s.shells.at(0).combustion->ignite = {{mb::Vec3d(0.0, -0.2, 0.0), 0.0, 0.1}};
  return s;
}

void runBurn(benchmark::State& state, const char* name) {
  mb::SimulationOptions o;
  o.threads = static_cast<int>(state.range(0));
  mb::Simulation sim(paperSize(name), o);
  sim.stepFrame();  // the lit disc starts burning and its fire starts moving
  std::map<std::string, double> systems;
  double wall = 0;
  int frames = 0, substeps = 0, pressureIterations = 0, couplingIterations = 0;
  std::size_t triangles = 0;
  for (auto _ : state) {
    const mb::FrameReport r = sim.stepFrame();
    for (const auto& [n, s] : r.systemSeconds) systems[n] += s;
    wall += r.wallSeconds;
    substeps += r.substeps;
    pressureIterations = std::max(pressureIterations, r.pressureIterations);
    couplingIterations = std::max(couplingIterations, r.couplingIterations);
    triangles = r.solids.at(0).elements;
    ++frames;
  }
  state.counters["frame_s"] = wall / frames;
  state.counters["substeps"] = double(substeps) / frames;
  state.counters["triangles"] = double(triangles);
  state.counters["pressure_iterations"] = pressureIterations;  // the most in a substep
  state.counters["coupling_iterations"] = couplingIterations;
  state.counters["burn_share"] = (systems["shell_burn"] + systems["shell_fuel"]) / wall;
  std::vector<std::pair<double, std::string>> top;
  for (const auto& [n, s] : systems) top.emplace_back(s / frames, n);
  std::sort(top.rbegin(), top.rend());
  for (std::size_t i = 0; i < std::min<std::size_t>(4, top.size()); ++i) state.counters[top[i].second + "_s"] = top[i].first;
}

// Fig. 1: 13K triangles in the paper.
void BM_Fig1PinnedSheet(benchmark::State& state) { runBurn(state, "paper/burning_pinned_sheet_paper"); }
// Fig. 12: 37K triangles in the paper.
void BM_Fig12PrescoredSheet(benchmark::State& state) { runBurn(state, "paper/burning_prescored_sheet_paper"); }

}  // namespace

BENCHMARK(BM_Fig1PinnedSheet)->Arg(2)->Unit(benchmark::kSecond)->Iterations(2)->UseRealTime();
BENCHMARK(BM_Fig12PrescoredSheet)->Arg(2)->Unit(benchmark::kSecond)->Iterations(2)->UseRealTime();

BENCHMARK_MAIN();
