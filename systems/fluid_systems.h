#pragma once
/// \file
/// The fluid's entities and systems. The order of registration is the order of the paper's step
/// (DESIGN.md part 2); the Schedule turns data conflicts into the graph's edges.
#include <string>

#include "engine/core/schedule.h"
#include "engine/core/world.h"
#include "engine/scene/scene_def.h"
#include "engine/solve/poisson.h"

namespace mb {

/// Creates the fluid domain entity (grids sized and initialised) plus one entity per source and per
/// obstacle (rasterised into the domain's cell kinds). Returns the fluid domain.
Entity createFluidEntities(World& world, const SceneDef& scene);

/// Registers, in step order: emission, prescribed_velocity (validation modes only), scalar advection
/// (smoke density, temperature and the reaction coordinate share one backtrace), cooling (when the scene
/// cools), the liquid (advect_liquid, particle_level_set), the fuel level set and combustion (fire) and
/// the intermediate velocity (advection and forces at the nodes; not in validation modes).
void registerFluidSystems(Schedule& schedule, const SceneDef& scene, Entity fluid);

/// True when the scene's solids, shells and kinematic objects are boundaries of its fluid (the coupling is
/// not None, the velocity is solved for, and there is a solid, a shell or a kinematic object).
bool solidsBoundFluid(const SceneDef& scene);

/// Two-way scenes (resolvedCoupling TwoWay, solidsBoundFluid): a CouplingForces on every solid that moves
/// (deformable or rigid); call after createDynamicsEntities.
void createCouplingEntities(World& world, const SceneDef& scene);
/// Registers coupling_pressure (two-way scenes): after the intermediate velocity, before the dynamics.
void registerCouplingSystems(Schedule& schedule, const SceneDef& scene, Entity fluid);
/// coupling_pressure (systems/coupling.cpp): the variable-density coupling solve and the forces it puts
/// on each moving solid's mesh nodes.
SystemDesc makeCouplingPressureSystem(const SceneDef& scene, Entity fluid);

/// Closes (weight 0 in `faces`, resized to the MAC face layouts, 1 elsewhere) the faces the scene's shells
/// cross where they are now: a cloth where its ShellMotion puts it, a sheet that does not move where its
/// mesh maps it. With u, v, w, those faces also take the shell's velocity at the crossing. Returns how many
/// faces it closed (0 without shells).
std::size_t closeShellFaces(World& world, const GridShape& g, FaceWeights& faces, Array3f* u = nullptr,
                            Array3f* v = nullptr, Array3f* w = nullptr);

/// Registers what ends the substep, after the solids' dynamics: rasterize_solids (where
/// solidsBoundFluid) and projection (not in validation modes).
void registerProjectionSystems(Schedule& schedule, const SceneDef& scene, Entity fluid);

// One factory per system (systems/<name>.cpp), each declaring its reads and writes.
SystemDesc makeEmissionSystem(const SceneDef& scene, Entity fluid);
/// shell_fuel (paper section VII): the gas each burning shell released this substep (shell_burn) enters
/// as a fuel band with a divergence source around the sheet's burning pieces (engine/fluid/burning.h).
SystemDesc makeShellFuelSystem(const SceneDef& scene, Entity fluid);
SystemDesc makeScalarAdvectionSystem(const SceneDef& scene, Entity fluid);
SystemDesc makeCoolingSystem(const SceneDef& scene, Entity fluid);
SystemDesc makeFuelBurningSystem(const SceneDef& scene, Entity fluid);
SystemDesc makeCombustionSystem(const SceneDef& scene, Entity fluid);
SystemDesc makeVelocitySystem(const SceneDef& scene, Entity fluid);
SystemDesc makeProjectionSystem(const SceneDef& scene, Entity fluid);
/// rasterize_solids (systems/coupling.cpp): SolidBoundary from the solids' embedded surfaces and the
/// kinematic objects at the end of the substep.
SystemDesc makeRasterizeSolidsSystem(const SceneDef& scene, Entity fluid);

/// Whether a pressure solve (projection, air band, coupling) failed: it stopped at max_iterations with its
/// true relative residual still above `tolerance` (systems/projection.cpp).
bool pressureSolveUnconverged(bool converged, double relativeResidual, double tolerance);
/// The cause a system throws with when fluid.pressure.unconverged is "error": which solve, its iteration
/// count and its residual against the tolerance (the Schedule adds the system and the frame).
std::string unconvergedMessage(const char* solve, int iterations, double residual, double tolerance);

/// Fuel volume inside the blue core (m^3), for stats; < 0 when the world has no fuel.
double fuelVolume(World& world, Entity fluid);

}  // namespace mb
