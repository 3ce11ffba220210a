#include "engine/run/runner.h"

#include <nlohmann/json.hpp>

#include <cinttypes>
#include <cstdio>
#include <iomanip>
#include <ostream>
#include <sstream>

#include "components/fluid_domain.h"
#include "components/fuel.h"
#include "components/liquid.h"
#include "components/mac_velocity.h"
#include "components/shell.h"
#include "components/solid_mesh.h"
#include "engine/io/ply_io.h"
#include "components/smoke_density.h"
#include "components/temperature.h"
#include "engine/io/atomic_file.h"
#include "engine/io/checkpoint.h"
#include "engine/io/vdb_io.h"
#include "engine/run/machine_memory.h"
#include "engine/scene/scene_json.h"

namespace mb {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::string frameFileName(const std::string& stem, int frame, const std::string& ext) {
  char buf[32];
  std::snprintf(buf, sizeof buf, ".%04d.", frame);
  return stem + buf + ext;
}

namespace {

std::string hex(std::uint64_t h) {
  char buf[24];
  std::snprintf(buf, sizeof buf, "%016" PRIx64, h);
  return buf;
}

// The resolved scene without its frame count: a bake may be extended with --frames on resume. The
// policy for unconverged pressure solves changes what is reported, not the state, so it may change too
// (and bakes begun before the key existed still resume).
std::string sceneIdentity(const std::string& sceneJson) {
  json j = json::parse(sceneJson);
  j.erase("frames");
  if (j.contains("fluid") && j["fluid"].contains("pressure") && j["fluid"]["pressure"].is_object())
    j["fluid"]["pressure"].erase("unconverged");
  return j.dump();
}

std::string mib(std::size_t bytes) {
  std::ostringstream os;
  os << std::fixed << std::setprecision(bytes >= (std::size_t(10) << 30) ? 0 : 1) << double(bytes) / 1048576.0 << " MiB";
  return os.str();
}

// A scene whose estimated peak does not fit is refused before anything is allocated or written: an
// unattended bake killed by the OOM killer hours in costs more than a refusal at once.
void checkMemory(const SceneDef& scene, const RunOptions& opt) {
  if (opt.force) return;
  const MachineMemory have = opt.memoryLimit > 0 ? MachineMemory{opt.memoryLimit, "the memory limit given"} : machineMemory();
  if (have.bytes == 0) return;  // nothing to compare with: do not refuse on a guess
  const std::size_t need = estimateMemory(scene);
  if (need <= have.bytes) return;
  const GridShape g = scene.fluid.shape();
  throw SceneError("", "estimated peak memory " + mib(need) + " (grid " + std::to_string(g.nx) + " x " +
                           std::to_string(g.ny) + " x " + std::to_string(g.nz) + ") exceeds the machine's " +
                           mib(have.bytes) + " (" + have.source + "); lower /fluid/resolution, or pass --force to run anyway");
}

// The path of an IoError and its cause without the path in front.
std::string causeOf(const IoError& e) {
  std::string cause = e.what();
  const std::string prefix = e.path.string() + ": ";
  if (cause.compare(0, prefix.size(), prefix) == 0) cause.erase(0, prefix.size());
  return cause;
}

}  // namespace

std::string statsLine(const SceneDef& scene, const FrameReport& r, int threads) {
  json j;
  j["frame"] = r.frame;
  j["time"] = r.time;
  j["substeps"] = r.substeps;
  j["wall_s"] = r.wallSeconds;
  json sys = json::object();
  for (const auto& [name, s] : r.systemSeconds) sys[name] = s;
  j["system_s"] = sys;
  j["threads"] = threads;
  j["max_velocity"] = r.maxVelocity;
  j["max_divergence"] = r.maxDivergence;
  j["pressure_iterations"] = r.pressureIterations;
  j["pressure_unconverged"] = r.pressureUnconverged;
  if (r.couplingIterations >= 0) j["coupling_iterations"] = r.couplingIterations;
  if (scene.fire) j["fuel_volume"] = r.fuelVolume;
  if (scene.liquid) {
    j["liquid_volume"] = r.liquidVolume;
    if (r.sprayVolume >= 0) j["spray_volume"] = r.sprayVolume;
    json p = {{"removed", r.removedParticles}};
    if (scene.liquid->particles) {
      p["positive"] = r.positiveParticles;
      p["negative"] = r.negativeParticles;
    }
    j["particles"] = p;
  }
  if (!r.solids.empty()) {
    json vol = json::object(), nodes = json::object(), elems = json::object(), melted = json::object();
    json burnt = json::object(), released = json::object(), latent = json::object(), unmet = json::object();
    for (const auto& s : r.solids) {
      vol[s.name] = s.volume;
      nodes[s.name] = s.nodes;
      elems[s.name] = s.elements;
      if (s.meltedVolume >= 0) melted[s.name] = s.meltedVolume;
      if (s.burntArea >= 0) burnt[s.name] = s.burntArea;
      if (s.fuelReleased >= 0) released[s.name] = s.fuelReleased;
      if (s.latentHeat >= 0) latent[s.name] = s.latentHeat;
      if (s.latentHeatUnmet >= 0) unmet[s.name] = s.latentHeatUnmet;
    }
    if (!latent.empty()) j["latent_heat"] = latent;
    if (!unmet.empty()) j["latent_heat_unmet"] = unmet;
    if (!melted.empty()) j["melted_volume"] = melted;
    if (!burnt.empty()) j["burnt_area"] = burnt;
    if (!released.empty()) j["fuel_released"] = released;
    j["solid_volume"] = vol;
    j["solid_nodes"] = nodes;
    j["solid_elements"] = elems;
  }
  j["state_hash"] = hex(r.stateHash);
  return j.dump();
}

namespace {

void writeFrame(Simulation& sim, const fs::path& dir, int frame) {
  World& w = sim.world();
  const Entity f = sim.fluid();
  const FluidDomain& dom = w.require<FluidDomain>(f);
  std::vector<VdbScalarView> scalars;
  if (auto* d = w.get<SmokeDensity>(f)) scalars.push_back({"density", &d->value, false, 0.0f, 1e-4f});
  if (auto* t = w.get<Temperature>(f))
    scalars.push_back({"temperature", &t->value, false, float(dom.ambientTemperature), 0.5f});
  if (auto* fuel = w.get<Fuel>(f)) {
    // The blue core as a narrow-band level set (3 cells each side), and the products' reaction
    // coordinate Y as "flame": 1 at the reaction front, fading as the hot gas burns out.
    scalars.push_back({"fuel", &fuel->phi, true, float(3.0 * dom.shape.dx), 0.0f});
    scalars.push_back({"flame", &fuel->reaction, false, 0.0f, 1e-3f});
  }
  if (auto* liquid = w.get<LiquidLevelSet>(f))
    scalars.push_back({"surface", &liquid->phi, true, float(3.0 * dom.shape.dx), 0.0f});
  std::vector<VdbVectorView> vectors;
  if (auto* v = w.get<MacVelocity>(f)) vectors.push_back({"vel", &v->u, &v->v, &v->w, 1e-6f});
  writeVdbFrame(dir / frameFileName("fluid", frame, "vdb"), dom.shape, scalars, vectors,
                {{"time", sim.time()}, {"frame", double(frame)}});
}

// A run killed while writing leaves its temporary behind (never a half-written final file); the
// next run in the directory sweeps them up.
void removeStaleTemporaries(const fs::path& dir) {
  for (const fs::path& sub : {dir, dir / "frames", dir / "checkpoints"}) {
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(sub, ec)) {
      const std::string name = e.path().filename().string();
      if (name.size() > 1 && name[0] == '.' && name.find(".tmp.") != std::string::npos) fs::remove(e.path(), ec);
    }
  }
}

// Per-vertex velocity as the three float columns of a PLY.
struct VelocityColumns {
  std::vector<float> x, y, z;
  explicit VelocityColumns(const std::vector<Vec3f>& v) : x(v.size()), y(v.size()), z(v.size()) {
    for (std::size_t i = 0; i < v.size(); ++i) { x[i] = v[i].x(); y[i] = v[i].y(); z[i] = v[i].z(); }
  }
};

// Each solid's embedded boundary surface in world space, with per-vertex temperature, reaction
// coordinate and velocity interpolated from the mesh nodes (DESIGN.md part 3: ENTITY.NNNN.ply; the
// velocity is zero for solids that do not move).
void writeSolids(Simulation& sim, const fs::path& dir, int frame) {
  World& w = sim.world();
  const auto& owners = w.owners<SolidMesh>();
  const auto& meshes = w.all<SolidMesh>();
  for (std::size_t i = 0; i < meshes.size(); ++i) {
    const SolidMesh& sm = meshes[i];
    const std::vector<float> temperature = interpolateToSurface(sm.surface, sm.temperature);
    const std::vector<float> reaction = interpolateToSurface(sm.surface, sm.reaction);
    const std::vector<Vec3f> velocity = sm.velocity.empty() ? std::vector<Vec3f>(sm.surface.vertices.size(), Vec3f::Zero())
                                                            : interpolateToSurface(sm.surface, sm.velocity);
    const VelocityColumns vel(velocity);
    writePly(dir / frameFileName(w.name(owners[i]), frame, "ply"), sm.surfaceWorld, sm.surface.triangles,
             {{"temperature", &temperature}, {"reaction", &reaction}, {"vx", &vel.x}, {"vy", &vel.y}, {"vz", &vel.z}});
  }
  // Shells: the pieces of the sheet still inside phi < 0, in the world.
  const auto& shellOwners = w.owners<SolidShell>();
  const auto& shells = w.all<SolidShell>();
  for (std::size_t i = 0; i < shells.size(); ++i) {
    const SolidShell& sh = shells[i];
    const std::vector<float> temperature = interpolateToShell(sh.shell, sh.temperature);
    const std::vector<float> reaction = interpolateToShell(sh.shell, sh.reaction);
    const std::vector<Vec3f> velocity = sh.velocity.empty() ? std::vector<Vec3f>(sh.shell.vertices.size(), Vec3f::Zero())
                                                            : interpolateToShell(sh.shell, sh.velocity);
    const VelocityColumns vel(velocity);
    std::vector<PlyProperty> props = {{"temperature", &temperature}, {"reaction", &reaction},
                                      {"vx", &vel.x}, {"vy", &vel.y}, {"vz", &vel.z}};
    // A burning shell's vertices say whether they can burn (0 in its non-flammable region).
    std::vector<float> burns;
    if (const ShellBurning* b = w.get<ShellBurning>(shellOwners[i])) {
      const ShellLevelSet& ls = w.require<ShellLevelSet>(shellOwners[i]);
      burns.resize(sh.shell.vertices.size());
      for (std::size_t v = 0; v < burns.size(); ++v) {
        const Vec2d l = (sh.shell.vertices[v].cast<double>() - ls.lattice.origin) / ls.lattice.unit();
        const int li = std::clamp(int(std::lround(l.x())), 0, ls.phi.nx - 1), lj = std::clamp(int(std::lround(l.y())), 0, ls.phi.ny - 1);
        burns[v] = b->weight.empty() || b->weight[std::size_t(lj) * ls.phi.nx + li] > 0 ? 1.0f : 0.0f;
      }
      props.push_back({"burns", &burns});
    }
    writePly(dir / frameFileName(w.name(shellOwners[i]), frame, "ply"), sh.shellWorld, sh.shell.triangles, props);
  }
}

// The spray (removed particles, paper section VI) as a point cloud with velocity and radius
// (DESIGN.md part 3: particles.NNNN.ply), for rendering droplets as in the paper's section IX.
void writeSpray(Simulation& sim, const fs::path& dir, int frame) {
  const SprayParticles* sp = sim.world().get<SprayParticles>(sim.fluid());
  if (!sp) return;
  const RemovedParticles& r = sp->set;
  std::vector<float> vel[3];
  for (int a = 0; a < 3; ++a) {
    vel[a].resize(r.size());
    for (std::size_t i = 0; i < r.size(); ++i) vel[a][i] = r.velocity[i][a];
  }
  writePly(dir / frameFileName("particles", frame, "ply"), r.position, {},
           {{"vx", &vel[0]}, {"vy", &vel[1]}, {"vz", &vel[2]}, {"radius", &r.radius}});
}

int readLastFrame(const fs::path& marker) {
  const std::string s = readFile(marker);
  try {
    std::size_t used = 0;
    const int n = std::stoi(s, &used);
    if (n < 0) throw std::invalid_argument("negative");
    return n;
  } catch (const std::exception&) {
    throw SceneError("--resume", marker.string() + " does not hold a frame number");
  }
}

}  // namespace

RunResult runBake(const SceneDef& sceneIn, const RunOptions& opt, std::ostream& progress) {
  SceneDef scene = sceneIn;
  if (opt.frames > 0) scene.frames = opt.frames;
  validate(scene);
  const std::string sceneJson = sceneToJson(scene);
  const fs::path dir = opt.outDir;
  const fs::path marker = dir / "last_frame";
  const fs::path statsPath = dir / "stats.jsonl";
  const fs::path ckDir = dir / "checkpoints";
  const auto checkpointPath = [&](int f) { return ckDir / frameFileName("state", f, "h5"); };

  // Decide everything that can be refused before the first byte is written.
  checkMemory(scene, opt);
  int startFrame = 0;
  std::vector<int> candidates;  // checkpoints to resume from, newest first
  std::vector<std::string> stats;
  if (opt.resume) {
    // A bake killed before it committed its first frame has nothing to continue: it starts from the
    // beginning (said on the stream even with --quiet: the user asked for something else).
    const int last = fs::exists(marker) ? readLastFrame(marker) : 0;
    if (last == 0)
      progress << "meltburn: --resume: no committed frame in " << dir.string() << "; starting from the beginning\n";
    if (fs::exists(dir / "scene.json") && sceneIdentity(readFile(dir / "scene.json")) != sceneIdentity(sceneJson))
      throw SceneError("--resume", "the scene differs from the one in " + (dir / "scene.json").string());
    for (int f = std::min(last, scene.frames); f >= 1; --f)
      if (fs::exists(checkpointPath(f))) candidates.push_back(f);
    if (last > 0 && candidates.empty()) throw SceneError("--resume", "no checkpoint at or before frame " + std::to_string(last));
  }

  SimulationOptions so;
  so.threads = opt.threads;
  Simulation sim(scene, so);
  if (!candidates.empty()) {
    // The newest checkpoint that reads back (readCheckpoint checks the stored state hash) and loads; a
    // corrupt or truncated newer one is passed over, said on the stream even with --quiet (the frames
    // after the one used are run again), and only when none is good does the resume stop.
    std::string rejected;
    for (const int f : candidates) {
      const fs::path p = checkpointPath(f);
      try {
        StateArchive state = readCheckpoint(p);
        state.text.clear();
        sim.loadState(state);
        if (sim.frame() != f) throw IoError(p, "holds frame " + std::to_string(sim.frame()) + ", not " + std::to_string(f));
        startFrame = f;
        break;
      } catch (const std::runtime_error& e) {  // IoError, or loadState's entry that does not fit
        progress << "meltburn: --resume: skipping " << e.what() << "\n";
        rejected += (rejected.empty() ? "" : "; ") + std::string(e.what());
      }
    }
    if (startFrame == 0)
      throw IoError(ckDir, "no checkpoint at or before frame " + std::to_string(candidates.front()) +
                               " reads back, cannot resume (" + rejected + ")");
    if (startFrame != candidates.front())
      progress << "meltburn: --resume: resuming from " << checkpointPath(startFrame).string() << " (frame "
               << startFrame << ") instead of frame " << candidates.front() << "\n";
  }
  if (opt.resume) {
    if (fs::exists(statsPath)) {
      std::istringstream in(readFile(statsPath));
      for (std::string line; std::getline(in, line);) {
        if (line.empty()) continue;
        json j = json::parse(line, nullptr, false);
        if (!j.is_discarded() && j.value("frame", 0) <= startFrame) stats.push_back(line);
      }
    }
  }


  fs::create_directories(dir / "frames");
  fs::create_directories(ckDir);
  removeStaleTemporaries(dir);
  if (!opt.resume && fs::exists(marker)) fs::remove(marker);  // a new bake: the old marker no longer holds
  writeFileAtomic(dir / "scene.json", sceneJson);

  RunResult result;
  result.firstFrame = startFrame + 1;
  result.lastFrame = startFrame;
  double wallTotal = 0;
  for (int frame = startFrame + 1; frame <= scene.frames; ++frame) {
    const FrameReport rep = sim.stepFrame();
    if (rep.pressureUnconverged > 0) {
      // Once per frame, even with --quiet: the frame's velocity is not divergence free to the tolerance.
      char residual[32];
      std::snprintf(residual, sizeof residual, "%.3g", rep.worstUnconvergedResidual);
      progress << "meltburn: warning: frame " << frame << ": " << rep.pressureUnconverged
               << " pressure solve(s) stopped at max_iterations " << scene.fluid.pressureMaxIterations
               << " above the tolerance " << scene.fluid.pressureTolerance << " (worst: system '"
               << rep.worstUnconvergedSystem << "', relative residual " << residual << ")\n";
    }
    // The frame's files, then its checkpoint, then stats.jsonl, then the marker: a failure anywhere
    // leaves the last committed frame as it was (stats.jsonl included), and the error names the file.
    const bool checkpointNow = frame % scene.output.checkpointEvery == 0 || frame == scene.frames;
    try {
      if (scene.output.vdb) writeFrame(sim, dir / "frames", frame);
      writeSolids(sim, dir / "frames", frame);
      writeSpray(sim, dir / "frames", frame);
      if (checkpointNow) {
        StateArchive& state = sim.snapshot();
        state.text["scene"] = sceneJson;
        writeCheckpoint(checkpointPath(frame), state);
      }
      stats.push_back(statsLine(scene, rep, sim.threads()));
      std::string all;
      for (const auto& l : stats) all += l + "\n";
      writeFileAtomic(statsPath, all);
      writeFileAtomic(marker, std::to_string(frame) + "\n");
    } catch (const IoError& e) {
      throw IoError(e.path, causeOf(e) + " (writing frame " + std::to_string(frame) + "; " +
                                (frame - 1 > 0 ? "frame " + std::to_string(frame - 1) + " is the last committed"
                                               : "no frame committed yet") + ")");
    }
    if (checkpointNow && scene.output.keepCheckpoints > 0) {
      // Keep the newest `keepCheckpoints` checkpoints. Only after the marker: pruning before it, a kill in
      // between left fewer checkpoints at or before the committed frame than promised (none with 1).
      int kept = 0;
      for (int f = frame; f >= 1; --f) {
        const fs::path p = checkpointPath(f);
        if (!fs::exists(p)) continue;
        if (++kept > scene.output.keepCheckpoints) {
          std::error_code ec;
          if (!fs::remove(p, ec) && ec)
            throw IoError(p, "remove an old checkpoint failed: " + ec.message());
        }
      }
    }
    result.lastFrame = frame;
    result.lastHash = rep.stateHash;
    wallTotal += rep.wallSeconds;
    if (!opt.quiet) {
      const int done = frame - startFrame, left = scene.frames - frame;
      const double eta = wallTotal / done * left;
      progress << scene.name << ": frame " << frame << "/" << scene.frames << "  substeps " << rep.substeps
               << "  " << std::fixed << std::setprecision(2) << rep.wallSeconds << " s/frame  ETA "
               << std::setprecision(0) << eta << " s" << std::defaultfloat << std::endl;
    }
  }
  return result;
}

}  // namespace mb
