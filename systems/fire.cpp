// Fire after Nguyen, Fedkiw, Jensen 2002 (paper section VII): the blue core's level set moves with the
// gas and burns into the fuel at the flame speed; the reaction turns fuel into hot products, with
// temperature, soot and the expansion across the front as a divergence source.
#include <algorithm>
#include <cmath>
#include <functional>
#include <memory>
#include <span>

#include "components/divergence_source.h"
#include "components/fluid_domain.h"
#include "components/fuel.h"
#include "components/mac_velocity.h"
#include "components/shell.h"
#include "components/solid_motion.h"
#include "components/smoke_density.h"
#include "components/temperature.h"
#include "engine/levelset/reinit.h"
#include "systems/fluid_params.h"
#include "systems/fluid_systems.h"

namespace mb {

namespace {

struct FuelBuffers {
  Array3f phiOut, scratch;
  ReinitWorkspace reinit;
  FaceWeights shellFaces;  // the faces the shells close now
  std::vector<std::uint32_t> nearShells;
  std::vector<std::uint8_t> nearMask, nearScratch;  // cellsNearClosedFaces' masks
};

// Reinitialising every few substeps keeps phi a distance function near the front (the normal speed
// term needs |grad phi| ~ 1) at a fraction of the cost of doing it every substep.
constexpr std::uint64_t kReinitEvery = 4;
constexpr int kBandCells = 5;

}  // namespace

SystemDesc makeFuelAdvectionSystem(const SceneDef& scene, Entity fluid) {
  SystemDesc d;
  d.name = "advect_fuel";
  d.access.read<FluidDomain>().read<MacVelocity>().write<Fuel>();
  const AdvectionScheme scheme = advectionScheme(scene.fluid);
  const FireParams params = fireParams(scene);
  // The blue core does not cross an unburnt sheet (the visibility of advect_scalars, for the fuel).
  const bool shells = !scene.shells.empty() && solidsBoundFluid(scene);
  if (shells) d.access.read<SolidShell>().read<ShellMotion>();
  auto b = std::make_shared<FuelBuffers>();
  d.run = [=](World& w, const StepContext& ctx) {
    const GridShape& g = w.require<FluidDomain>(fluid).shape;
    const MacVelocity& vel = w.require<MacVelocity>(fluid);
    Fuel& fuel = w.require<Fuel>(fluid);
    if (!b->phiOut.sameShape(fuel.phi)) {
      b->phiOut.resize(g.nx, g.ny, g.nz);
      b->scratch.resize(g.nx, g.ny, g.nz);
    }
    std::function<void(const Array3f&, Array3f&)> visible;
    if (shells && closeShellFaces(w, g, b->shellFaces) > 0) {
      cellsNearClosedFaces(g, b->shellFaces, visibilityReach(vel.u, vel.v, vel.w, ctx.dt, g.dx), b->nearShells,
                           b->nearMask, b->nearScratch);
      visible = [&](const Array3f& phi, Array3f& advected) {
        const CellScalarField f{&phi, &advected, nullptr, float(params.bandWidth * g.dx)};
        advectCellScalarsVisible(g, vel.u, vel.v, vel.w, ctx.dt, b->shellFaces, b->nearShells,
                                 std::span<const CellScalarField>(&f, 1));
      };
    }
    advectFuel(g, vel.u, vel.v, vel.w, ctx.dt, scheme, params, fuel.phi, b->phiOut, b->scratch, visible);
    // Copied back, not swapped, so the component's grid keeps its allocation (see advect_scalars).
    std::copy(b->phiOut.data.begin(), b->phiOut.data.end(), fuel.phi.data.begin());
    if (ctx.step % kReinitEvery == kReinitEvery - 1) reinitialize(g, fuel.phi, kBandCells, b->reinit, 2);
    // The products' reaction coordinate Y is advected with the other cell scalars (advect_scalars, which
    // shares one backtrace among them).
  };
  return d;
}

SystemDesc makeCombustionSystem(const SceneDef& scene, Entity fluid) {
  SystemDesc d;
  d.name = "combustion";
  d.access.read<FluidDomain>().write<Fuel>().write<Temperature>().write<SmokeDensity>().write<DivergenceSource>();
  const FireParams params = fireParams(scene);
  d.run = [=](World& w, const StepContext& ctx) {
    const GridShape& g = w.require<FluidDomain>(fluid).shape;
    Fuel& fuel = w.require<Fuel>(fluid);
    combust(g, ctx.dt, params, fuel.phi, fuel.reaction, w.require<Temperature>(fluid).value,
            w.require<SmokeDensity>(fluid).value, w.require<DivergenceSource>(fluid).value);
  };
  return d;
}

}  // namespace mb
