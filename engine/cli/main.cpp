// The meltburn command (DESIGN.md part 3): run, check, graph. Exit 0 on success, 2 for a bad scene or
// bad arguments, 1 for a failure while running.
#include <CLI/CLI.hpp>

#include <iostream>

#include "engine/core/simulation.h"
#include "engine/io/io_error.h"
#include "engine/run/machine_memory.h"
#include "engine/run/runner.h"
#include "engine/scene/scene_json.h"

namespace {

int fail(int code, const std::string& where, const std::string& what) {
  std::cerr << "meltburn: " << (where.empty() ? "" : where + ": ") << what << std::endl;
  return code;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"meltburn: melting and burning solids into liquids and gases"};
  app.require_subcommand(1);
  std::string scenePath;
  mb::RunOptions run;

  auto* runCmd = app.add_subcommand("run", "simulate a scene and write its frames, checkpoints and stats");
  runCmd->add_option("scene", scenePath, "scene file (JSON)")->required();
  runCmd->add_option("--out", run.outDir, "output directory")->capture_default_str();
  // CLI11's PositiveNumber would answer "Value 0 not in range 0.000000 to 1.797...e308".
  const CLI::Validator atLeastOne(
      [](std::string& v) {
        try {
          return std::stoll(v) >= 1 ? std::string() : std::string("must be at least 1");
        } catch (const std::exception&) {
          return std::string("must be a whole number of frames, at least 1");
        }
      },
      "N >= 1");
  runCmd->add_option("--frames", run.frames, "number of frames (overrides the scene)")->check(atLeastOne);
  runCmd->add_option("--threads", run.threads, "worker threads (0 = all cores)")->check(CLI::NonNegativeNumber);
  runCmd->add_flag("--resume", run.resume, "continue from the last committed frame in --out");
  runCmd->add_flag("--quiet", run.quiet, "no progress on stderr");
  runCmd->add_flag("--force", run.force, "run even if the estimated peak memory exceeds the machine's");

  auto* checkCmd = app.add_subcommand("check", "validate a scene, print it resolved and estimate its memory");
  checkCmd->add_option("scene", scenePath, "scene file (JSON)")->required();
  auto* graphCmd = app.add_subcommand("graph", "print the step graph as Graphviz DOT");
  graphCmd->add_option("scene", scenePath, "scene file (JSON)")->required();

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : 2;
  }

  try {
    const mb::SceneDef scene = mb::loadScene(scenePath);
    if (checkCmd->parsed()) {
      const mb::GridShape g = scene.fluid.shape();
      std::cout << mb::sceneToJson(scene);
      std::cerr << "grid " << g.nx << " x " << g.ny << " x " << g.nz << " cells (dx " << g.dx << " m), "
                << "estimated peak memory " << mb::estimateMemory(scene) / (1024.0 * 1024.0) << " MiB";
      const mb::MachineMemory have = mb::machineMemory();
      if (have.bytes > 0) std::cerr << " (this machine: " << have.bytes / (1024.0 * 1024.0) << " MiB, " << have.source << ")";
      std::cerr << "\n";
      return 0;
    }
    if (graphCmd->parsed()) {
      mb::Simulation sim(scene);
      std::cout << sim.schedule().dot();
      return 0;
    }
    mb::runBake(scene, run, std::cerr);
    if (!run.quiet) std::cerr << "output in " << std::filesystem::absolute(run.outDir).string() << "\n";
    return 0;
  } catch (const mb::SceneError& e) {
    return fail(2, scenePath, e.what());
  } catch (const mb::SystemError& e) {
    return fail(1, "run failed", e.what());
  } catch (const mb::IoError& e) {
    return fail(1, "i/o", e.what());
  } catch (const std::exception& e) {
    return fail(1, "", e.what());
  }
}
