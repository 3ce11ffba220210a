#pragma once
/// \file
/// The embeddable engine: a World built from a SceneDef, its step Schedule, and the Stepper that cuts
/// each frame into CFL-limited substeps landing exactly on the frame boundary. A host drives it frame by
/// frame, may hand in its own tbb::task_arena (or a thread count), and registers callbacks for progress
/// and cancellation. Output files are the Runner's business (engine/run/runner.h), not this class's.
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <tbb/task_arena.h>

#include "engine/core/schedule.h"
#include "engine/core/world.h"
#include "engine/io/state_archive.h"
#include "engine/scene/scene_def.h"


namespace mb {

struct SimulationOptions {
  int threads = 0;                    ///< worker threads; 0 = all cores (ignored when arena is given)
  tbb::task_arena* arena = nullptr;   ///< the host's arena, which the simulation then uses for all work
  bool checkFinite = true;            ///< scan what each system wrote for NaN/Inf (stops with the cell named)
};

/// What one frame did, for progress and stats.jsonl.
struct FrameReport {
  int frame = 0;                      ///< 1-based number of the frame just completed
  double time = 0;                    ///< simulated time at its end, s
  int substeps = 0;
  double wallSeconds = 0;
  std::vector<std::pair<std::string, double>> systemSeconds;
  double maxVelocity = 0;             ///< m/s, largest face velocity component at the end of the frame
  double maxDivergence = 0;           ///< 1/s, after the last projection of the frame
  int pressureIterations = 0;         ///< largest count over the frame's substeps
  int couplingIterations = -1;        ///< the two-way coupling solve's largest count; < 0 without one
  double fuelVolume = -1;             ///< m^3, inside the blue core; < 0 when the scene has no fire
  double liquidVolume = -1;           ///< m^3, inside the liquid's level set; < 0 when the scene has no liquid
  /// m^3 of liquid in the spray: removed particles times dx^3 / particles_per_cell (the share of a cell
  /// one marker particle stands for); < 0 when the scene has no particle level set.
  double sprayVolume = -1;
  /// Particle level set counts (scenes with a liquid and particles): positive and negative marker
  /// particles, and removed (spray) particles.
  std::size_t positiveParticles = 0, negativeParticles = 0, removedParticles = 0;
  struct Solid {
    std::string name;
    double volume;                    ///< m^3 inside the embedded surface (shells: m^2 of sheet left)
    std::size_t nodes, elements;      ///< of the simulation mesh
    /// m^3 of liquid its melt has released so far (particles that left it times the share of a cell each
    /// stands for); < 0 for a solid that does not melt into liquid.
    double meltedVolume = -1;
    /// A burning shell (paper section IX): m^2 of sheet its reaction has consumed and m^3 of gaseous fuel
    /// it has sourced so far; < 0 for anything else.
    double burntArea = -1, fuelReleased = -1;
    /// A solid with latent heat (SolidDef::latentHeat > 0): J its melt has taken from the fluid so far, and J
    /// it needed that the fluid could not give (cells at the melting temperature); < 0 for anything else.
    double latentHeat = -1, latentHeatUnmet = -1;
  };
  std::vector<Solid> solids;
  std::uint64_t stateHash = 0;
  /// Pressure solves of the frame (the projection's, a liquid's air band's, the two-way coupling's) that
  /// stopped at max_iterations above their tolerance, and the worst of them: its system and its relative
  /// residual (with fluid.pressure.unconverged = "error" the first one stops the frame instead).
  int pressureUnconverged = 0;
  std::string worstUnconvergedSystem;
  double worstUnconvergedResidual = 0;
};

struct SubstepInfo {
  int frame = 0;
  int substep = 0;
  double dt = 0;
  double time = 0;                    ///< at the end of the substep
  double frameFraction = 0;           ///< how much of the frame is done, in [0, 1]
};

/// Thrown out of stepFrame when a callback asked to stop; the state is then mid-frame.
struct Cancelled : std::runtime_error {
  Cancelled() : std::runtime_error("cancelled by the host") {}
};

class Simulation {
 public:
  /// Validates the scene (throws SceneError) and builds the world and the step graph.
  explicit Simulation(SceneDef scene, SimulationOptions options = {});
  ~Simulation();
  Simulation(const Simulation&) = delete;
  Simulation& operator=(const Simulation&) = delete;

  const SceneDef& scene() const { return scene_; }
  World& world() { return world_; }
  Schedule& schedule() { return schedule_; }
  Entity fluid() const { return fluid_; }
  int threads() const;

  /// Runs substeps until the next frame boundary. Throws SystemError (system, frame, cause) on failure.
  FrameReport stepFrame();
  int frame() const { return frame_; }          ///< frames completed
  double time() const { return time_; }

  /// Called after each substep / each frame; return false to cancel (stepFrame throws Cancelled).
  void onSubstep(std::function<bool(const SubstepInfo&)> fn) { onSubstep_ = std::move(fn); }
  void onFrame(std::function<bool(const FrameReport&)> fn) { onFrame_ = std::move(fn); }

  /// The whole state (every State field of every component, time, frame and step counters).
  StateArchive saveState() { return snapshot(); }
  /// The same, copied into an archive the simulation keeps, so that taking it every frame (hash,
  /// checkpoint) reuses the same memory instead of faulting in a fresh state-sized copy. Valid until the
  /// next call; the caller may add text entries (the runner adds the scene), which the next call clears.
  StateArchive& snapshot();
  /// Restores a state saved from a simulation of the same scene; throws std::runtime_error naming the
  /// entry when names or sizes differ.
  void loadState(const StateArchive& state);
  std::uint64_t stateHash();

  /// Runs `fn` inside this simulation's arena (the host's or our own).
  void execute(const std::function<void()>& fn);

 private:
  void build();
  double substepLength(double remaining);
  double maxSpeed();

  SceneDef scene_;
  SimulationOptions options_;
  std::unique_ptr<tbb::task_arena> ownArena_;
  World world_;
  Schedule schedule_;
  Entity fluid_;
  int frame_ = 0;
  double time_ = 0;
  std::uint64_t step_ = 0;
  std::function<bool(const SubstepInfo&)> onSubstep_;
  std::function<bool(const FrameReport&)> onFrame_;
  StateArchive snapshot_;
};

}  // namespace mb
