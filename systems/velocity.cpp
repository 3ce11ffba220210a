// The intermediate velocity u* of the paper's section VIII: self-advection and body forces (buoyancy,
// vorticity confinement, gravity where it applies) computed at the grid nodes; only the change goes
// back to the faces.
#include <memory>

#include "components/fluid_domain.h"
#include "components/mac_velocity.h"
#include "components/smoke_density.h"
#include "components/temperature.h"
#include "engine/fluid/velocity.h"
#include "systems/fluid_params.h"
#include "systems/fluid_systems.h"

namespace mb {

SystemDesc makeVelocitySystem(const SceneDef& scene, Entity fluid) {
  SystemDesc d;
  d.name = "velocity";
  d.access.read<FluidDomain>().read<SmokeDensity>().read<Temperature>().write<MacVelocity>();
  const FluidDef f = scene.fluid;
  const bool liquid = scene.liquid.has_value();
  const AdvectionScheme scheme = advectionScheme(f);
  auto ws = std::make_shared<NodeVelocityWorkspace>();
  d.run = [=](World& w, const StepContext& ctx) {
    const FluidDomain& dom = w.require<FluidDomain>(fluid);
    MacVelocity& vel = w.require<MacVelocity>(fluid);
    VelocityForces forces;
    const SmokeDensity* smoke = w.get<SmokeDensity>(fluid);  // absent in liquid scenes
    forces.density = smoke ? &smoke->value : nullptr;
    forces.temperature = &w.require<Temperature>(fluid).value;
    forces.buoyancyAlpha = f.buoyancyDensity;
    forces.buoyancyBeta = f.buoyancyTemperature;
    forces.ambientTemperature = f.ambientTemperature;
    forces.gravity = f.gravity;
    // Gas at ambient density is in hydrostatic balance: gravity acts through the Boussinesq buoyancy
    // terms only (Fedkiw, Stam, Jensen 2001). A liquid falls: gravity is applied directly, and the free
    // surface's pressure balances it where the liquid rests.
    forces.applyGravity = liquid;
    if (liquid) forces.buoyancyAlpha = forces.buoyancyBeta = 0;
    forces.vorticityEpsilon = liquid ? 0.0 : f.vorticity;  // confinement is the smoke's (FSJ 2001)
    ws->resize(dom.shape, scheme == AdvectionScheme::MacCormack, forces.vorticityEpsilon > 0);
    // The static obstacles' faces belong to the projection, like the walls' (the moving solids' are
    // rasterized after this system; their faces take the solid's velocity in the projection).
    intermediateVelocity(dom.shape, dom.boundary, ctx.dt, scheme, forces, vel.u, vel.v, vel.w, *ws, &dom.cellKind);
  };
  return d;
}

}  // namespace mb
