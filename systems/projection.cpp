// Pressure projection (paper eq. 2-3): makes the intermediate face velocity divergence free, or equal
// to the divergence sources of fire and fuel injection, with walls, open sides and static obstacles.
#include <memory>

#include "components/divergence_source.h"
#include "components/fluid_domain.h"
#include "components/liquid.h"
#include "components/mac_velocity.h"
#include "components/pressure.h"
#include "components/solver_stats.h"
#include "engine/fluid/projection.h"
#include "systems/fluid_systems.h"

namespace mb {


// Cells of air that receive the liquid's velocity: the level set's WENO5 stencil and the particles' RK3
// reach about 3 cells past the surface in a CFL-1 step; the velocity advection's trace a few more.
constexpr int kExtrapolationBand = 5;

SystemDesc makeProjectionSystem(const SceneDef& scene, Entity fluid) {
  SystemDesc d;
  d.name = "projection";
  d.access.read<FluidDomain>().read<DivergenceSource>().write<MacVelocity>().write<Pressure>().write<SolverStats>();
  ProjectionOptions opt;
  opt.method = scene.fluid.pressureMethod == PressureMethod::MGPCG ? ProjectionOptions::Method::MGPCG
                                                                   : ProjectionOptions::Method::Cholmod;
  opt.tolerance = scene.fluid.pressureTolerance;
  opt.maxIterations = scene.fluid.pressureMaxIterations;
  auto projector = std::make_shared<PressureProjector>();
  projector->setOptions(opt);
  const bool liquid = scene.liquid.has_value();
  if (liquid) d.access.read<LiquidLevelSet>();
  auto extrapolation = std::make_shared<MacExtrapolationWorkspace>();
  d.run = [=](World& w, const StepContext& ctx) {
    const FluidDomain& dom = w.require<FluidDomain>(fluid);
    MacVelocity& vel = w.require<MacVelocity>(fluid);
    // With a liquid, the cells outside it are air, at p = 0 on the sub-cell surface (ghost fluid); the
    // liquid's velocity is then extended into the air for the next advection.
    const ProjectionStats st =
        liquid ? projector->projectFreeSurface(dom.shape, w.require<LiquidLevelSet>(fluid).phi, dom.cellKind, dom.boundary,
                                               ctx.dt, dom.gasDensity, vel.u, vel.v, vel.w, w.require<Pressure>(fluid).value,
                                               &w.require<DivergenceSource>(fluid).value)
               : projector->project(dom.shape, dom.cellKind, dom.boundary, ctx.dt, dom.gasDensity, vel.u, vel.v, vel.w,
                                    w.require<Pressure>(fluid).value, &w.require<DivergenceSource>(fluid).value);
    if (liquid)
      projector->extendLiquidVelocity(dom.shape, w.require<LiquidLevelSet>(fluid).phi, kExtrapolationBand, vel.u,
                                      vel.v, vel.w, *extrapolation);
    SolverStats& ss = w.require<SolverStats>(fluid);
    ss.iterations = st.iterations;
    ss.relativeResidual = st.relativeResidual;
    ss.maxDivergence = st.maxDivergence;
    ss.seconds = st.seconds;
  };
  return d;
}

}  // namespace mb
