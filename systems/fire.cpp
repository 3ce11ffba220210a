// Fire after Nguyen, Fedkiw, Jensen 2002 (paper section VII): the blue core's level set moves with the
// gas and burns into the fuel at the flame speed; the reaction turns fuel into hot products, with
// temperature, soot and the expansion across the front as a divergence source.
#include <algorithm>
#include <cmath>
#include <memory>

#include "components/divergence_source.h"
#include "components/fluid_domain.h"
#include "components/fuel.h"
#include "components/smoke_density.h"
#include "components/temperature.h"
#include "engine/levelset/reinit.h"
#include "systems/fluid_params.h"
#include "systems/fluid_systems.h"

namespace mb {

namespace {

struct FuelBuffers {
  Array3f phiOut;
  ReinitWorkspace reinit;
};

// Reinitialising every few substeps keeps phi a distance function near the front (the normal speed
// term needs |grad phi| ~ 1) at a fraction of the cost of doing it every substep.
constexpr std::uint64_t kReinitEvery = 4;
constexpr int kBandCells = 5;

}  // namespace

SystemDesc makeFuelBurningSystem(const SceneDef& scene, Entity fluid) {
  SystemDesc d;
  // The blue core's front burns into the fuel at the flame speed (Nguyen et al. 2002 eq. 1-2). Its motion
  // with the gas is advect_scalars', which runs before it: the fuel level set shares the other cell
  // scalars' backtraces and their visibility pass at the shells (the blue core does not cross an unburnt
  // sheet).
  d.name = "blue_core";
  d.access.read<FluidDomain>().write<Fuel>();
  const FireParams params = fireParams(scene);
  auto b = std::make_shared<FuelBuffers>();
  d.run = [=](World& w, const StepContext& ctx) {
    const GridShape& g = w.require<FluidDomain>(fluid).shape;
    Fuel& fuel = w.require<Fuel>(fluid);
    burnFuelFront(g, ctx.dt, params, fuel.phi, b->phiOut);
    // Copied back, not swapped, so the component's grid keeps its allocation (see advect_scalars).
    std::copy(b->phiOut.data.begin(), b->phiOut.data.end(), fuel.phi.data.begin());
    if (ctx.step % kReinitEvery == kReinitEvery - 1) reinitialize(g, fuel.phi, kBandCells, b->reinit, 2);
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
