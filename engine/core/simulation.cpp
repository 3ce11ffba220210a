#include "engine/core/simulation.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <sstream>
#include <type_traits>

#include "components/fluid_domain.h"
#include "components/mac_velocity.h"
#include "components/material_level_set.h"
#include "components/melt_particles.h"
#include "components/solver_stats.h"
#include "systems/liquid_systems.h"
#include "engine/core/parallel.h"
#include "components/shell.h"
#include "components/solid_mesh.h"
#include "systems/fluid_systems.h"
#include "systems/solid_systems.h"

namespace mb {

namespace {

constexpr std::size_t kScanBlock = 1 << 15;

// Index of the first non-finite value, or npos.
template <class T>
std::size_t firstNonFinite(const T* a, std::size_t n) {
  constexpr std::size_t npos = std::numeric_limits<std::size_t>::max();
  return deterministicReduce<std::size_t>(
      n, kScanBlock, npos,
      [&](std::size_t lo, std::size_t hi) {
        // The exponent bits all set (Inf, NaN), tested branch-free over chunks so the scan vectorizes; the
        // index is looked for only in a chunk that has one.
        using Bits = std::conditional_t<sizeof(T) == 4, std::uint32_t, std::uint64_t>;
        constexpr Bits kExp = sizeof(T) == 4 ? Bits(0x7f800000u) : Bits(0x7ff0000000000000ull);
        constexpr std::size_t kChunk = 256;
        for (std::size_t c = lo; c < hi; c += kChunk) {
          const std::size_t e = std::min(hi, c + kChunk);
          Bits any = 0;
          for (std::size_t i = c; i < e; ++i) {
            Bits b;
            std::memcpy(&b, a + i, sizeof(T));
            any |= Bits((b & kExp) == kExp);
          }
          if (any)
            for (std::size_t i = c; i < e; ++i)
              if (!std::isfinite(a[i])) return i;
        }
        return npos;
      },
      [](std::size_t x, std::size_t y) { return std::min(x, y); });
}

std::string cellName(const Array3f& a, std::size_t idx) {
  const std::size_t i = idx % a.nx, j = (idx / a.nx) % a.ny, k = idx / (std::size_t(a.nx) * a.ny);
  std::ostringstream os;
  os << "(" << i << ", " << j << ", " << k << ")";
  return os.str();
}

// Throws at the first non-finite value in the visited arrays, naming the array and the cell.
struct FiniteCheck final : World::NamedVisitor, FieldVisitor {
  std::string prefix;
  void begin(const std::string& p) override { prefix = p; }
  FieldVisitor& fields() override { return *this; }
  void grid(std::string_view name, Array3f& a, FieldRole) override {
    const std::size_t bad = firstNonFinite(a.ptr(), a.size());
    if (bad != std::numeric_limits<std::size_t>::max()) {
      std::ostringstream os;
      os << "non-finite value " << a.data[bad] << " in " << prefix << name << " at cell " << cellName(a, bad);
      throw std::runtime_error(os.str());
    }
  }
  void grid(std::string_view, Array3u8&, FieldRole) override {}
  void values(std::string_view name, std::vector<float>& a, FieldRole) override {
    const std::size_t bad = firstNonFinite(a.data(), a.size());
    if (bad != std::numeric_limits<std::size_t>::max())
      throw std::runtime_error("non-finite value in " + prefix + std::string(name) + " at element " + std::to_string(bad));
  }
  void values(std::string_view name, std::vector<double>& a, FieldRole) override {
    const std::size_t bad = firstNonFinite(a.data(), a.size());
    if (bad != std::numeric_limits<std::size_t>::max())
      throw std::runtime_error("non-finite value in " + prefix + std::string(name) + " at element " + std::to_string(bad));
  }
  void values(std::string_view, std::vector<std::int64_t>&, FieldRole) override {}
  void values(std::string_view, std::vector<std::uint8_t>&, FieldRole) override {}
  void values(std::string_view, std::vector<std::int8_t>&, FieldRole) override {}
  void points(std::string_view name, std::vector<Vec3f>& a, FieldRole) override {
    const std::size_t bad = a.empty() ? std::numeric_limits<std::size_t>::max() : firstNonFinite(a[0].data(), 3 * a.size());
    if (bad != std::numeric_limits<std::size_t>::max())
      throw std::runtime_error("non-finite value in " + prefix + std::string(name) + " at element " +
                               std::to_string(bad / 3) + " (" + std::string(1, "xyz"[bad % 3]) + ")");
  }
};

static_assert(sizeof(Vec3f) == 3 * sizeof(float), "points are stored as 3N floats");

// Copies State arrays into an archive (save) or back out of it (load).
struct ArchiveVisitor final : World::NamedVisitor, FieldVisitor {
  StateArchive* archive;
  bool load;
  std::string prefix;
  ArchiveVisitor(StateArchive* a, bool l) : archive(a), load(l) {}
  void begin(const std::string& p) override { prefix = p; }
  FieldVisitor& fields() override { return *this; }
  // Grids (fixedSize) must match the stored length; value arrays take it.
  template <class V>
  void move(std::map<std::string, V>& map, std::string_view name, V& values, bool fixedSize) {
    const std::string key = prefix + std::string(name);
    if (!load) { map[key] = values; return; }  // copy-assignment reuses the entry's storage
    auto it = map.find(key);
    if (it == map.end()) throw std::runtime_error("state has no entry '" + key + "'");
    if (fixedSize && it->second.size() != values.size())
      throw std::runtime_error("state entry '" + key + "' has " + std::to_string(it->second.size()) +
                               " values, expected " + std::to_string(values.size()));
    values = it->second;
  }
  void grid(std::string_view n, Array3f& a, FieldRole r) override { if (r == FieldRole::State) move(archive->f32, n, a.data, true); }
  void grid(std::string_view n, Array3u8& a, FieldRole r) override { if (r == FieldRole::State) move(archive->u8, n, a.data, true); }
  void values(std::string_view n, std::vector<float>& a, FieldRole r) override { if (r == FieldRole::State) move(archive->f32, n, a, false); }
  void values(std::string_view n, std::vector<double>& a, FieldRole r) override { if (r == FieldRole::State) move(archive->f64, n, a, false); }
  void values(std::string_view n, std::vector<std::int64_t>& a, FieldRole r) override { if (r == FieldRole::State) move(archive->i64, n, a, false); }
  void values(std::string_view n, std::vector<std::uint8_t>& a, FieldRole r) override { if (r == FieldRole::State) move(archive->u8, n, a, false); }
  // int8 arrays (particle signs) are stored bit for bit in the u8 map: the archive has no signed byte type.
  void values(std::string_view n, std::vector<std::int8_t>& a, FieldRole r) override {
    if (r != FieldRole::State) return;
    std::vector<std::uint8_t>& bytes = load ? scratch : archive->u8[prefix + std::string(n)];
    // memcpy only when there are bytes: an empty vector's data() may be null, and memcpy from or to null
    // is undefined even for 0 bytes (UBSan: a dry melt-into-liquid scene has no particle signs yet).
    if (!load) {
      bytes.resize(a.size());
      if (!a.empty()) std::memcpy(bytes.data(), a.data(), a.size());
      return;
    }
    move(archive->u8, n, bytes, false);
    a.resize(bytes.size());
    if (!bytes.empty()) std::memcpy(a.data(), bytes.data(), bytes.size());
  }
  // 3-vectors go to the f32 map as 3N floats, x0 y0 z0 x1 ... (the numpy (N, 3) layout).
  void points(std::string_view n, std::vector<Vec3f>& a, FieldRole r) override {
    if (r != FieldRole::State) return;
    const std::string key = prefix + std::string(n);
    if (!load) {
      std::vector<float>& f = archive->f32[key];
      f.resize(3 * a.size());
      if (!a.empty()) std::memcpy(f.data(), a[0].data(), f.size() * sizeof(float));
      return;
    }
    auto it = archive->f32.find(key);
    if (it == archive->f32.end()) throw std::runtime_error("state has no entry '" + key + "'");
    const std::vector<float>& f = it->second;
    if (f.size() % 3 != 0)
      throw std::runtime_error("state entry '" + key + "' has " + std::to_string(f.size()) +
                               " values, not a whole number of 3-vectors");
    a.resize(f.size() / 3);
    if (!a.empty()) std::memcpy(a[0].data(), f.data(), f.size() * sizeof(float));
  }
  std::vector<std::uint8_t> scratch;
};

// Adds a substep's unconverged pressure solves of one system to the frame's count and keeps the worst.
void countUnconverged(FrameReport& rep, int solves, double residual, const char* system) {
  if (solves <= 0) return;
  rep.pressureUnconverged += solves;
  if (rep.worstUnconvergedSystem.empty() || residual > rep.worstUnconvergedResidual) {
    rep.worstUnconvergedSystem = system;
    rep.worstUnconvergedResidual = residual;
  }
}

}  // namespace

Simulation::Simulation(SceneDef scene, SimulationOptions options)
    : scene_(std::move(scene)), options_(options) {
  validate(scene_);
  scene_.coupling = resolvedCoupling(scene_);
  scene_.liquid = resolvedLiquid(scene_);
  scene_.fire = resolvedFire(scene_);
  if (!options_.arena && options_.threads > 0)
    ownArena_ = std::make_unique<tbb::task_arena>(options_.threads);
  build();
}

Simulation::~Simulation() = default;

int Simulation::threads() const {
  if (options_.arena) return options_.arena->max_concurrency();
  if (ownArena_) return ownArena_->max_concurrency();
  return tbb::this_task_arena::max_concurrency();
}

void Simulation::execute(const std::function<void()>& fn) {
  if (options_.arena) options_.arena->execute(fn);
  else if (ownArena_) ownArena_->execute(fn);
  else fn();
}

void Simulation::build() {
  execute([&] {
    fluid_ = createFluidEntities(world_, scene_);
    createSolidEntities(world_, scene_);
    createMeltEntities(world_, scene_);
    createShellEntities(world_, scene_);
    createDynamicsEntities(world_);
    checkSolidsInsideDomainWalls(world_, scene_);
    createCouplingEntities(world_, scene_);
    registerSolidSystems(schedule_, scene_, fluid_);
    registerShellSystems(schedule_, scene_, fluid_);
    // The solids move over the substep before the projection sees them (paper section VIII): the fluid's
    // velocity is made divergence free against their effective velocity.
    registerFluidSystems(schedule_, scene_, fluid_);
    registerCouplingSystems(schedule_, scene_, fluid_);
    registerDynamicsSystems(schedule_, scene_);
    registerProjectionSystems(schedule_, scene_, fluid_);
  });
  if (options_.checkFinite) {
    schedule_.setAfterSystem([](World& w, const StepContext&, const SystemDesc& s) {
      std::vector<ComponentId> ids;
      for (const auto& item : s.access.writes) ids.push_back(item.id);
      FiniteCheck check;
      w.visitFields(check, ids);
    });
  }
}

double Simulation::maxSpeed() {
  const MacVelocity& vel = world_.require<MacVelocity>(fluid_);
  double m = std::max({maxAbs(vel.u.data), maxAbs(vel.v.data), maxAbs(vel.w.data)});
  return m;
}

// CFL-limited substep that lands exactly on the frame boundary: when less than two steps remain the
// rest is split evenly, so no sliver of a step is left for last.
double Simulation::substepLength(double remaining) {
  const FluidDomain& dom = world_.require<FluidDomain>(fluid_);
  double speed = maxSpeed();
  for (const auto& src : scene_.sources)
    if (time_ + remaining >= src.start && time_ < src.end) speed = std::max(speed, src.velocity.norm());
  double dt = scene_.maxDt;
  if (speed > 0) dt = std::min(dt, scene_.cfl * dom.shape.dx / speed);
  // The blue core's front moves at S relative to the gas with an explicit upwind step: S dt <= dx.
  if (scene_.fire) dt = std::min(dt, dom.shape.dx / scene_.fire->flameSpeed);
  if (dt >= remaining * (1 - 1e-9)) return remaining;
  if (dt > 0.5 * remaining) return 0.5 * remaining;
  return dt;
}

FrameReport Simulation::stepFrame() {
  const auto t0 = std::chrono::steady_clock::now();
  const int frame = frame_ + 1;
  const double frameStart = time_;
  const double frameEnd = frame / scene_.fps;
  FrameReport rep;
  rep.frame = frame;
  schedule_.resetTimers();
  SolverStats* ss = world_.get<SolverStats>(fluid_);
  int substep = 0;
  execute([&] {
    while (time_ < frameEnd) {
      const double remaining = frameEnd - time_;
      const double dt = substepLength(remaining);
      StepContext ctx{dt, time_, frame, substep, step_};
      schedule_.run(world_, ctx);
      time_ = (dt == remaining) ? frameEnd : time_ + dt;
      ++step_;
      ++substep;
      if (ss) {
        rep.pressureIterations = std::max(rep.pressureIterations, ss->iterations);
        rep.couplingIterations = std::max(rep.couplingIterations, ss->couplingIterations);
        rep.maxDivergence = ss->maxDivergence;
        countUnconverged(rep, ss->unconverged, ss->unconvergedResidual, "projection");
        countUnconverged(rep, ss->couplingUnconverged, ss->couplingUnconvergedResidual, "coupling_pressure");
      }
      if (onSubstep_) {
        SubstepInfo info{frame, substep, dt, time_, (time_ - frameStart) / (frameEnd - frameStart)};
        if (!onSubstep_(info)) throw Cancelled();
      }
    }
    rep.maxVelocity = maxSpeed();
    rep.fuelVolume = fuelVolume(world_, fluid_);
    rep.liquidVolume = liquidVolume(world_, fluid_);
    if (scene_.liquid && scene_.liquid->particles) rep.sprayVolume = sprayVolume(world_, fluid_, scene_.liquid->particlesPerCell);
    const ParticleCounts pc = liquidParticleCounts(world_, fluid_);
    rep.positiveParticles = pc.positive;
    rep.negativeParticles = pc.negative;
    rep.removedParticles = pc.removed;
    const auto& owners = world_.owners<SolidMesh>();
    const auto& meshes = world_.all<SolidMesh>();
    for (std::size_t i = 0; i < meshes.size(); ++i) {
      const MeltParticles* mp = world_.get<MeltParticles>(owners[i]);
      rep.solids.push_back({world_.name(owners[i]), meshes[i].volume, meshes[i].mesh.nodeCount(), meshes[i].mesh.tetCount(),
                            mp ? mp->meltedVolume() : -1.0});
      const MaterialLevelSet* ls = world_.get<MaterialLevelSet>(owners[i]);
      if (mp && ls && ls->def.latentHeat > 0) {
        rep.solids.back().latentHeat = mp->latentHeat.at(0);
        rep.solids.back().latentHeatUnmet = mp->latentHeat.at(1);
      }
    }
    const auto& shellOwners = world_.owners<SolidShell>();
    const auto& shells = world_.all<SolidShell>();
    for (std::size_t i = 0; i < shells.size(); ++i) {
      const ShellBurning* b = world_.get<ShellBurning>(shellOwners[i]);
      rep.solids.push_back({world_.name(shellOwners[i]), shells[i].area, shells[i].mesh.nodeCount(), shells[i].mesh.triCount(),
                            -1.0, b ? b->consumedArea() : -1.0, b ? b->fuelReleased() : -1.0});
    }
    // The frame counts as done before the hash, so the report's hash is the state's after the frame: what
    // stateHash() gives then, and after loading that frame's checkpoint.
    frame_ = frame;
    rep.stateHash = stateHash();
  });
  rep.time = time_;
  rep.substeps = substep;
  for (std::size_t i = 0; i < schedule_.size(); ++i)
    rep.systemSeconds.emplace_back(schedule_.system(i).name, schedule_.systemSeconds()[i]);
  rep.wallSeconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (onFrame_ && !onFrame_(rep)) throw Cancelled();
  return rep;
}

StateArchive& Simulation::snapshot() {
  StateArchive& a = snapshot_;
  ArchiveVisitor v(&a, false);
  world_.visitFields(v);
  a.f64["sim/time"] = {time_};
  a.i64["sim/frame"] = {frame_};
  a.i64["sim/step"] = {static_cast<std::int64_t>(step_)};
  a.text.clear();
  return a;
}

void Simulation::loadState(const StateArchive& state) {
  auto need = [&](auto& map, const char* key) -> const auto& {
    auto it = map.find(key);
    if (it == map.end() || it->second.size() != 1) throw std::runtime_error(std::string("state has no entry '") + key + "'");
    return it->second[0];
  };
  const double t = need(state.f64, "sim/time");
  const auto f = need(state.i64, "sim/frame");
  const auto st = need(state.i64, "sim/step");
  ArchiveVisitor v(const_cast<StateArchive*>(&state), true);
  world_.visitFields(v);
  time_ = t;
  frame_ = static_cast<int>(f);
  step_ = static_cast<std::uint64_t>(st);
}

std::uint64_t Simulation::stateHash() { return snapshot().hash(); }

}  // namespace mb
