// Burning sheets at the paper's resolutions (issue 13): Fig. 1's pinned cloth sheet on 121 x 193 x 121 cells
// and Fig. 12's prescored sheet on 121 x 193 x 85, from scenes/burning_pinned_sheet.json and
// scenes/burning_prescored_sheet.json with the fluid refined to 121 cells across and the sheet's lattice to
// the paper's triangle counts. A disc of the sheet is lit at t = 0, so the timed frames burn from the start.
// Reports seconds per frame (wall), the burning systems' share (shell_burn + shell_fuel), the largest
// systems, the triangles and the substeps. The paper: 5-15 minutes per frame; the target: 10 s.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <map>
#include <string>
#include <vector>

#include "engine/core/simulation.h"
#include "engine/scene/scene_json.h"

namespace {

mb::SceneDef paperSize(const char* name, int levels) {
  mb::SceneDef s = mb::loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/" + name + ".json");
  s.fluid.resolution = 121;
  s.output.vdb = false;
  mb::ShellDef& sh = s.shells.at(0);
  sh.refinementLevels = levels;
  sh.combustion->ignite = {{mb::Vec3d(0.0, -0.2, 0.0), 0.0, 0.1}};
  return s;
}

void runBurn(benchmark::State& state, const char* name, int levels) {
  mb::SimulationOptions o;
  o.threads = static_cast<int>(state.range(0));
  mb::Simulation sim(paperSize(name, levels), o);
  sim.stepFrame();  // the lit disc starts burning and its fire starts moving
  std::map<std::string, double> systems;
  double wall = 0;
  int frames = 0, substeps = 0;
  std::size_t triangles = 0;
  for (auto _ : state) {
    const mb::FrameReport r = sim.stepFrame();
    for (const auto& [n, s] : r.systemSeconds) systems[n] += s;
    wall += r.wallSeconds;
    substeps += r.substeps;
    triangles = r.solids.at(0).elements;
    ++frames;
  }
  state.counters["frame_s"] = wall / frames;
  state.counters["substeps"] = double(substeps) / frames;
  state.counters["triangles"] = double(triangles);
  state.counters["burn_share"] = (systems["shell_burn"] + systems["shell_fuel"]) / wall;
  std::vector<std::pair<double, std::string>> top;
  for (const auto& [n, s] : systems) top.emplace_back(s / frames, n);
  std::sort(top.rbegin(), top.rend());
  for (std::size_t i = 0; i < std::min<std::size_t>(4, top.size()); ++i) state.counters[top[i].second + "_s"] = top[i].first;
}

// Fig. 1: 13K triangles in the paper; the 0.6 m sheet at h0 0.05 m and 3 levels has ~12K when refined.
void BM_Fig1PinnedSheet(benchmark::State& state) { runBurn(state, "burning_pinned_sheet", 3); }
// Fig. 12: 37K triangles in the paper.
void BM_Fig12PrescoredSheet(benchmark::State& state) { runBurn(state, "burning_prescored_sheet", 3); }

}  // namespace

BENCHMARK(BM_Fig1PinnedSheet)->Arg(2)->Unit(benchmark::kSecond)->Iterations(2)->UseRealTime();
BENCHMARK(BM_Fig12PrescoredSheet)->Arg(2)->Unit(benchmark::kSecond)->Iterations(2)->UseRealTime();

BENCHMARK_MAIN();
