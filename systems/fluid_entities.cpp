// Creation of the fluid's entities from a scene, and the registration of its systems in step order.
#include <algorithm>
#include <cmath>

#include "components/divergence_source.h"
#include "components/emitter.h"
#include "components/fluid_domain.h"
#include "components/fuel.h"
#include "components/mac_velocity.h"
#include "components/obstacle.h"
#include "components/pressure.h"
#include "components/smoke_density.h"
#include "components/solid_boundary.h"
#include "components/solver_stats.h"
#include "components/temperature.h"
#include "engine/core/parallel.h"
#include "engine/fluid/combustion.h"
#include "engine/levelset/geometry.h"
#include "engine/levelset/shape.h"
#include "systems/fluid_systems.h"
#include "systems/liquid_systems.h"

namespace mb {

namespace {

// Cells whose centre lies within `band` of the inside of the shape (band 0: inside only), with the
// shape's signed distance there.
void rasterise(const ShapeDef& s, const GridShape& g, double band, std::vector<std::uint32_t>& cells,
               std::vector<float>* phi) {
  Vec3d lo, hi;
  shapeBounds(s, lo, hi);
  int l[3], h[3];
  const int n[3] = {g.nx, g.ny, g.nz};
  for (int d = 0; d < 3; ++d) {
    l[d] = std::isfinite(lo[d]) ? std::max(0, int(std::floor((lo[d] - band - g.origin[d]) / g.dx - 0.5))) : 0;
    h[d] = std::isfinite(hi[d]) ? std::min(n[d] - 1, int(std::ceil((hi[d] + band - g.origin[d]) / g.dx - 0.5))) : n[d] - 1;
  }
  for (int k = l[2]; k <= h[2]; ++k)
    for (int j = l[1]; j <= h[1]; ++j)
      for (int i = l[0]; i <= h[0]; ++i) {
        const double d = signedDistance(s, g.cellCenter(i, j, k));
        if (d <= band) {
          cells.push_back(static_cast<std::uint32_t>(i + std::size_t(g.nx) * (j + std::size_t(g.ny) * k)));
          if (phi) phi->push_back(static_cast<float>(d));
        }
      }
}

}  // namespace

Entity createFluidEntities(World& world, const SceneDef& scene) {
  const FluidDef& f = scene.fluid;
  const GridShape g = f.shape();
  const Entity fluid = world.create("fluid");

  FluidDomain dom;
  dom.shape = g;
  dom.boundary = f.boundary;
  // The pressure's density: the liquid's in liquid scenes (the air above a free surface is at p = 0).
  dom.gasDensity = scene.liquid ? scene.liquid->density : f.density;
  dom.ambientTemperature = f.ambientTemperature;
  dom.cellKind.resize(g.nx, g.ny, g.nz, static_cast<std::uint8_t>(CellKind::Fluid));
  for (std::size_t i = 0; i < scene.obstacles.size(); ++i) {
    const ObstacleDef& o = scene.obstacles[i];
    std::vector<std::uint32_t> cells;
    rasterise(o.shape, g, 0.0, cells, nullptr);
    for (auto c : cells) dom.cellKind.data[c] = static_cast<std::uint8_t>(CellKind::Solid);
    const Entity e = world.create(o.name.empty() ? "obstacle" + std::to_string(i) : o.name);
    world.add(e, Obstacle{o.shape});
  }
  world.add(fluid, std::move(dom));

  MacVelocity vel;
  vel.u.resize(g.nx + 1, g.ny, g.nz);
  vel.v.resize(g.nx, g.ny + 1, g.nz);
  vel.w.resize(g.nx, g.ny, g.nz + 1);
  world.add(fluid, std::move(vel));
  // Liquid scenes carry no smoke; their temperature field is the liquid's (advected with it, read by
  // melting), starting at the liquid's temperature.
  if (!scene.liquid) {
    SmokeDensity smoke;
    smoke.value.resize(g.nx, g.ny, g.nz);
    world.add(fluid, std::move(smoke));
  }
  Temperature temp;
  temp.value.resize(g.nx, g.ny, g.nz, static_cast<float>(f.ambientTemperature));
  // The liquid starts at its temperature and the air around it at ambient: a solid half in hot water
  // warms on the wet side only.
  if (scene.liquid && scene.liquid->shape) {
    const ShapeDef& shape = *scene.liquid->shape;
    const float tl = static_cast<float>(scene.liquid->temperature);
    parallelBlocks(std::size_t(g.ny) * g.nz, 1, [&](std::size_t lo, std::size_t hi) {
      for (std::size_t r = lo; r < hi; ++r) {
        const int j = int(r % g.ny), k = int(r / g.ny);
        for (int i = 0; i < g.nx; ++i)
          if (signedDistance(shape, g.cellCenter(i, j, k)) < 0) temp.value(i, j, k) = tl;
      }
    });
  }
  world.add(fluid, std::move(temp));
  Pressure p;
  p.value.resize(g.nx, g.ny, g.nz);
  world.add(fluid, std::move(p));
  DivergenceSource div;
  div.value.resize(g.nx, g.ny, g.nz);
  world.add(fluid, std::move(div));
  world.add(fluid, SolverStats{});
  if (solidsBoundFluid(scene)) world.add(fluid, SolidBoundary{});
  if (scene.fire) {
    Fuel fuel;
    // No fuel yet: phi at the edge of the band that the output and the level-set tools use.
    fuel.phi.resize(g.nx, g.ny, g.nz, static_cast<float>(5.0 * g.dx));
    fuel.reaction.resize(g.nx, g.ny, g.nz, 0.0f);
    world.add(fluid, std::move(fuel));
  }

  for (std::size_t i = 0; i < scene.sources.size(); ++i) {
    Emitter em;
    em.def = scene.sources[i];
    // Fuel and liquid sources union their shape into a level set (the blue core, the liquid) and sinks
    // subtract theirs, so they keep a band around it.
    const double band = em.def.kind == SourceKind::Smoke ? 0.0 : 3.0 * g.dx;
    rasterise(em.def.shape, g, band, em.cells, &em.cellPhi);
    const auto inside = std::count_if(em.cellPhi.begin(), em.cellPhi.end(), [](float p) { return p <= 0; });
    em.coveredVolume = double(inside) * g.dx * g.dx * g.dx;
    const Entity e = world.create(em.def.name.empty() ? "source" + std::to_string(i) : em.def.name);
    world.add(e, std::move(em));
  }
  createLiquidEntities(world, scene, fluid);
  return fluid;
}

void registerFluidSystems(Schedule& s, const SceneDef& scene, Entity fluid) {
  // Validation modes prescribe the velocity instead of solving for it.
  const bool prescribed = scene.liquid && scene.liquid->velocity;
  s.add(makeEmissionSystem(scene, fluid));
  // Burning shells source their gas like the emitters (after the emission clears the divergence).
  bool burns = false;
  for (const ShellDef& d : scene.shells) burns = burns || bool(d.combustion);
  if (burns && scene.fire) s.add(makeShellFuelSystem(scene, fluid));
  if (prescribed) s.add(makePrescribedVelocitySystem(scene, fluid));
  s.add(makeScalarAdvectionSystem(scene, fluid));
  if (scene.fluid.temperatureCooling > 0) s.add(makeCoolingSystem(scene, fluid));
  if (scene.liquid) {
    auto buffers = makeLiquidBuffers();
    s.add(makeLiquidAdvectionSystem(scene, fluid, buffers));
    s.add(makeParticleLevelSetSystem(scene, fluid, buffers));
  }
  if (scene.fire) {
    s.add(makeFuelBurningSystem(scene, fluid));
    s.add(makeCombustionSystem(scene, fluid));
  }
  if (!prescribed) s.add(makeVelocitySystem(scene, fluid));
}

bool solidsBoundFluid(const SceneDef& scene) {
  return resolvedCoupling(scene) != CouplingKind::None && !(scene.liquid && scene.liquid->velocity) &&
         !(scene.solids.empty() && scene.kinematics.empty() && scene.shells.empty());
}

void registerProjectionSystems(Schedule& s, const SceneDef& scene, Entity fluid) {
  if (scene.liquid && scene.liquid->velocity) return;  // validation modes: the velocity is prescribed
  if (solidsBoundFluid(scene)) s.add(makeRasterizeSolidsSystem(scene, fluid));
  if (scene.liquid && (solidsBoundFluid(scene) || !scene.obstacles.empty())) s.add(makeLiquidInSolidsSystem(scene, fluid));
  s.add(makeProjectionSystem(scene, fluid));
}

double fuelVolume(World& world, Entity fluid) {
  const Fuel* fuel = world.get<Fuel>(fluid);
  if (!fuel) return -1.0;
  return levelSetVolume(world.require<FluidDomain>(fluid).shape, fuel->phi);
}

}  // namespace mb
