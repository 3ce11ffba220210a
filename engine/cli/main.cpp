// The meltburn command (DESIGN.md part 3): run, check, graph, and the pictures: preview, plot. Exit 0 on success, 2 for a bad scene or
// bad arguments, 1 for a failure while running.
#include <CLI/CLI.hpp>

#include <tbb/info.h>
#include <tbb/task_arena.h>

#include <iostream>

#include "engine/core/simulation.h"
#include "engine/io/io_error.h"
#include "engine/io/png_io.h"
#include "engine/render/plot.h"
#include "engine/render/preview.h"
#include "engine/run/machine_memory.h"
#include "engine/run/runner.h"
#include "engine/scene/scene_json.h"

namespace {

int fail(int code, const std::string& where, const std::string& what) {
  std::cerr << "meltburn: " << (where.empty() ? "" : where + ": ") << what << std::endl;
  return code;
}

// "A:B", "A:", ":B" or "A" (frame numbers >= 1) into first and last (-1: through the last).
std::string parseFrameRange(const std::string& v, int& first, int& last) {
  const auto num = [](const std::string& t, int& out) {
    try {
      std::size_t used = 0;
      const long long x = std::stoll(t, &used);
      if (used != t.size() || x < 1 || x > 9999) return false;
      out = int(x);
      return true;
    } catch (const std::exception&) {
      return false;
    }
  };
  const std::size_t c = v.find(':');
  const std::string a = c == std::string::npos ? v : v.substr(0, c), b = c == std::string::npos ? v : v.substr(c + 1);
  first = 1;
  last = -1;
  if (!a.empty() && !num(a, first)) return "--frames: '" + a + "' is not a frame number (1..9999)";
  if (!b.empty() && !num(b, last)) return "--frames: '" + b + "' is not a frame number (1..9999)";
  if (last >= 0 && last < first) return "--frames: the range " + v + " is empty";
  return "";
}

// "WxH" into width and height.
std::string parseSize(const std::string& v, int& w, int& h) {
  const std::size_t x = v.find('x');
  try {
    if (x == std::string::npos) throw std::invalid_argument(v);
    std::size_t u1 = 0, u2 = 0;
    w = std::stoi(v.substr(0, x), &u1);
    h = std::stoi(v.substr(x + 1), &u2);
    if (u1 != x || u2 != v.size() - x - 1 || w < 16 || h < 16 || w > 8192 || h > 8192) throw std::invalid_argument(v);
  } catch (const std::exception&) {
    return "--size: expected WIDTHxHEIGHT, 16..8192 each, got '" + v + "'";
  }
  return "";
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
  bool runPreview = false;
  runCmd->add_flag("--preview", runPreview, "after the bake, render DIR/preview/ as `meltburn preview DIR` does");

  std::string outDir, outDir2, frameRange, size = "640x360", plotOut;
  int previewThreads = 0, sheetEvery = 0;
  bool noMovie = false;
  auto* previewCmd = app.add_subcommand("preview", "render OUTDIR/preview/NNNN.png, sheet.png and movie.mp4 from a bake's files");
  previewCmd->add_option("outdir", outDir, "the bake's directory (meltburn run --out)")->required();
  previewCmd->add_option("--frames", frameRange, "frames A:B (either end may be left out)");
  previewCmd->add_option("--size", size, "picture size WIDTHxHEIGHT")->capture_default_str();
  previewCmd->add_option("--threads", previewThreads, "worker threads (0 = all cores)")->check(CLI::NonNegativeNumber);
  previewCmd->add_option("--every", sheetEvery, "every Nth frame on the contact sheet (0: at most 24 tiles)")->check(CLI::NonNegativeNumber);
  previewCmd->add_flag("--no-movie", noMovie, "do not make movie.mp4");
  auto* plotCmd = app.add_subcommand("plot", "draw a bake's stats.jsonl as PNG (a second bake is overlaid)");
  plotCmd->add_option("outdir", outDir, "the bake's directory")->required();
  plotCmd->add_option("outdir2", outDir2, "a second bake to compare with");
  plotCmd->add_option("--out", plotOut, "the PNG to write (default OUTDIR/stats.png)");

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

  if (previewCmd->parsed() || plotCmd->parsed()) {
    // A directory that is not a bake is a bad argument (exit 2), like a bad scene.
    for (const std::string& d : {outDir, outDir2}) {
      if (d.empty()) continue;
      const char* needed = previewCmd->parsed() ? "scene.json" : "stats.jsonl";
      if (!std::filesystem::exists(std::filesystem::path(d) / needed))
        return fail(2, d, std::string("not a bake directory (no ") + needed + ")");
    }
    try {
      if (plotCmd->parsed()) {
        std::vector<std::filesystem::path> dirs{outDir};
        if (!outDir2.empty()) dirs.push_back(outDir2);
        const mb::StatsPlot plot = mb::readStatsPlot(dirs);
        const std::filesystem::path file = plotOut.empty() ? std::filesystem::path(outDir) / "stats.png" : std::filesystem::path(plotOut);
        mb::writePng(file, mb::drawStatsPlot(plot));
        std::cerr << "plot: " << file.string() << "\n";
        return 0;
      }
      mb::PreviewOptions po;
      std::string bad = frameRange.empty() ? std::string() : parseFrameRange(frameRange, po.first, po.last);
      if (bad.empty()) bad = parseSize(size, po.width, po.height);
      if (!bad.empty()) return fail(2, "", bad);
      po.sheetEvery = sheetEvery;
      po.movie = !noMovie;
      tbb::task_arena arena(previewThreads > 0 ? previewThreads : tbb::info::default_concurrency());
      const mb::PreviewResult r = arena.execute([&] { return mb::writePreview(outDir, po, std::cerr); });
      std::cerr << "rendered " << r.frames.size() << " frame(s), " << r.secondsPerFrame << " s per frame\n";
      return 0;
    } catch (const mb::SceneError& e) {
      return fail(2, outDir + "/scene.json", e.what());
    } catch (const mb::IoError& e) {
      return fail(1, "i/o", e.what());
    } catch (const std::exception& e) {
      return fail(1, "", e.what());
    }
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
    if (runPreview) {
      mb::PreviewOptions po;
      tbb::task_arena arena(run.threads > 0 ? run.threads : tbb::info::default_concurrency());
      std::ostream quiet(nullptr);  // a stream without a buffer drops what it is given
      const mb::PreviewResult r = arena.execute([&] { return mb::writePreview(run.outDir, po, run.quiet ? quiet : std::cerr); });
      if (!run.quiet) std::cerr << "preview: " << r.frames.size() << " frame(s), " << r.secondsPerFrame << " s per frame\n";
    }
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
