// Pressure projection (paper eq. 2-3): makes the intermediate face velocity divergence free, or equal
// to the divergence sources of fire and fuel injection, with walls, open sides and static obstacles.
#include <cstdio>
#include <memory>
#include <stdexcept>
#include <string>

#include "components/divergence_source.h"
#include "components/fluid_domain.h"
#include "components/liquid.h"
#include "components/mac_velocity.h"
#include "components/pressure.h"
#include "components/solid_boundary.h"
#include "components/solver_stats.h"
#include "engine/fluid/projection.h"
#include "engine/core/parallel.h"
#include "systems/fluid_systems.h"
#include "systems/liquid_systems.h"

namespace mb {


// Cells of air that receive the liquid's velocity: the level set's WENO5 stencil and the particles' RK3
// reach about 3 cells past the surface in a CFL-1 step; the velocity advection's trace a few more.
constexpr int kExtrapolationBand = 5;

bool pressureSolveUnconverged(bool converged, double relativeResidual, double tolerance) {
  // MGPCG's `converged` is false also when it stops early because p vanished in the A-norm with the
  // residual already tiny; only a true residual still above the tolerance is a solve that failed.
  return !converged && relativeResidual > tolerance;
}

std::string unconvergedMessage(const char* solve, int iterations, double residual, double tolerance) {
  char buf[256];
  std::snprintf(buf, sizeof buf,
                "%s stopped at max_iterations %d with relative residual %.3g above the tolerance %.3g "
                "(fluid.pressure.unconverged is \"error\")",
                solve, iterations, residual, tolerance);
  return buf;
}

SystemDesc makeProjectionSystem(const SceneDef& scene, Entity fluid) {
  SystemDesc d;
  d.name = "projection";
  d.access.read<FluidDomain>().read<DivergenceSource>().write<MacVelocity>().write<Pressure>().write<SolverStats>();
  ProjectionOptions opt;
  opt.method = scene.fluid.pressureMethod == PressureMethod::MGPCG ? ProjectionOptions::Method::MGPCG
                                                                   : ProjectionOptions::Method::Cholmod;
  opt.tolerance = scene.fluid.pressureTolerance;
  opt.maxIterations = scene.fluid.pressureMaxIterations;
  const bool failUnconverged = scene.fluid.pressureUnconverged == UnconvergedPolicy::Error;
  // Moving solids and kinematic objects (systems/coupling.cpp): their cells are Solid, their faces move.
  const bool bound = solidsBoundFluid(scene);
  if (bound) d.access.read<SolidBoundary>();
  auto projector = std::make_shared<PressureProjector>();
  projector->setOptions(opt);
  const bool liquid = scene.liquid.has_value();
  if (liquid) d.access.read<LiquidLevelSet>();
  // Volume control (Kim et al. 2007): a uniform divergence in the liquid's cells from the controller.
  const bool control = liquid && scene.liquid->volumeControl.enabled && !scene.liquid->velocity;
  const LiquidVolumeControlDef controlDef = liquid ? scene.liquid->volumeControl : LiquidVolumeControlDef{};
  const LiquidDef liquidDef = liquid ? *scene.liquid : LiquidDef{};
  if (control) {
    d.access.write<LiquidVolumeControl>();
    if (scene.liquid->particles && controlDef.countSpray) d.access.read<SprayParticles>();
  }
  auto controlledSource = std::make_shared<Array3f>();
  auto extrapolation = std::make_shared<MacExtrapolationWorkspace>();
  auto airBand = std::make_shared<AirBandWorkspace>();
  d.run = [=](World& w, const StepContext& ctx) {
    const FluidDomain& dom = w.require<FluidDomain>(fluid);
    MacVelocity& vel = w.require<MacVelocity>(fluid);
    const Array3f* source = &w.require<DivergenceSource>(fluid).value;
    const SolidBoundary* sb = bound ? &w.require<SolidBoundary>(fluid) : nullptr;
    const Array3u8& kinds = sb ? sb->cellKind : dom.cellKind;
    const Array3f* su = sb ? &sb->u : nullptr;
    const Array3f* sv = sb ? &sb->v : nullptr;
    const Array3f* sw = sb ? &sb->w : nullptr;
    const FaceWeights* closed = sb && sb->closedFaces ? &sb->faces : nullptr;  // faces thin shells cross
    if (control) {
      const GridShape& g = dom.shape;
      const double c = volumeControlDivergence(controlDef, g.dx * g.dx * g.dx, controlledLiquidVolume(w, fluid, liquidDef),
                                               ctx.dt, w.require<LiquidVolumeControl>(fluid));
      // The projection reads the source at Fluid (liquid) cells only, so c may go everywhere.
      Array3f& s = *controlledSource;
      if (!(s.nx == g.nx && s.ny == g.ny && s.nz == g.nz && s.size() == std::size_t(g.nx) * g.ny * g.nz))
        s.resize(g.nx, g.ny, g.nz);
      const float* given = source->size() == s.size() ? source->ptr() : nullptr;
      float* out = s.ptr();
      const float cf = static_cast<float>(c);
      parallelBlocks(s.size(), std::size_t(1) << 16, [&](std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) out[i] = (given ? given[i] : 0.0f) + cf;
      });
      source = &s;
    }
    // With a liquid, the cells outside it are air, at p = 0 on the sub-cell surface (ghost fluid); the
    // liquid's velocity is then extended into the air for the next advection.
    const ProjectionStats st =
        liquid ? projector->projectFreeSurface(dom.shape, w.require<LiquidLevelSet>(fluid).phi, kinds, dom.boundary,
                                               ctx.dt, dom.gasDensity, vel.u, vel.v, vel.w, w.require<Pressure>(fluid).value,
                                               source, su, sv, sw, closed)
               : projector->project(dom.shape, kinds, dom.boundary, ctx.dt, dom.gasDensity, vel.u, vel.v, vel.w,
                                    w.require<Pressure>(fluid).value, &w.require<DivergenceSource>(fluid).value, su, sv, sw,
                                    closed);
    // A solve that stopped at max_iterations leaves divergence behind; it is counted for stats.jsonl
    // and a warning, or stops the bake when the scene says so (before the velocity is extended from it).
    int unconverged = 0;
    double worst = 0;
    if (pressureSolveUnconverged(st.converged, st.relativeResidual, opt.tolerance)) {
      if (failUnconverged)
        throw std::runtime_error(unconvergedMessage("the pressure solve", st.iterations, st.relativeResidual, opt.tolerance));
      unconverged = 1;
      worst = st.relativeResidual;
    }
    if (liquid) {
      const Array3f& phi = w.require<LiquidLevelSet>(fluid).phi;
      projector->extendLiquidVelocity(dom.shape, phi, kExtrapolationBand, vel.u, vel.v, vel.w, *extrapolation, su, sv, sw);
      // The constant extension's divergence in the air next to the surface costs the level set volume in
      // its advection (engine/fluid/projection.h; the 32 x 16 x 16 dam break's liquid plus spray: -16% over
      // 2 s without this, -2% with it): one more solve over the band makes it divergence free, holding the
      // liquid's and the walls' faces.
      const ProjectionStats band = makeAirBandDivergenceFree(dom.shape, phi, kinds, dom.boundary, kExtrapolationBand,
                                                             opt, vel.u, vel.v, vel.w, *airBand);
      if (pressureSolveUnconverged(band.converged, band.relativeResidual, opt.tolerance)) {
        if (failUnconverged)
          throw std::runtime_error(unconvergedMessage("the air band's solve", band.iterations, band.relativeResidual, opt.tolerance));
        ++unconverged;
        worst = std::max(worst, band.relativeResidual);
      }
    }
    SolverStats& ss = w.require<SolverStats>(fluid);
    ss.unconverged = unconverged;
    ss.unconvergedResidual = worst;
    ss.iterations = st.iterations;
    ss.relativeResidual = st.relativeResidual;
    ss.maxDivergence = st.maxDivergence;
    ss.seconds = st.seconds;
  };
  return d;
}

}  // namespace mb
