// Advection of the fluid's cell-centred scalars through the MAC velocity: smoke density, temperature and,
// in fire scenes, the products' reaction coordinate and the blue core's level set, in ONE system. They move through the same velocity
// over the same dt, so one RK2 backtrace (and for MacCormack one forward trace) per cell serves all of them
// (advectCellScalars); the traces' MAC velocity samples cost several times a scalar sample, which is why
// this beats one system per field running side by side. Newtonian cooling stays its own small system.
#include <algorithm>
#include <array>
#include <cmath>
#include <memory>

#include "components/fluid_domain.h"
#include "components/fuel.h"
#include "components/mac_velocity.h"
#include "components/shell.h"
#include "components/solid_motion.h"
#include "components/smoke_density.h"
#include "components/temperature.h"
#include "engine/core/parallel.h"
#include "systems/fluid_params.h"
#include "systems/fluid_systems.h"

namespace mb {

namespace {

// Buffers of the advected fields, allocated on first use and reused (out is swapped with the field).
struct ScalarBuffers {
  std::array<Array3f, 4> out, scratch;
  DeparturePoints departure;
  FaceWeights shellFaces;             // the faces the shells close now
  std::vector<std::uint32_t> nearShells;
  std::vector<std::uint8_t> nearMask, nearScratch;  // cellsNearClosedFaces' masks
};

// q <- a + (q - a) * factor, the exact solution of a linear relaxation toward a over dt.
void relax(Array3f& q, float a, float factor) {
  parallelBlocks(q.size(), 1 << 14, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t i = lo; i < hi; ++i) q.data[i] = a + (q.data[i] - a) * factor;
  });
}

}  // namespace

SystemDesc makeScalarAdvectionSystem(const SceneDef& scene, Entity fluid) {
  SystemDesc d;
  d.name = "advect_scalars";
  const bool fire = scene.fire.has_value();
  d.access.read<FluidDomain>().read<MacVelocity>().write<SmokeDensity>().write<Temperature>();
  // The reaction coordinate Y travels with the gas (Nguyen et al. 2002, section 4), and so does the fuel
  // level set (its burning at the flame speed is blue_core's, systems/fire.cpp).
  if (fire) d.access.write<Fuel>();
  // Outside the domain there is no fuel: phi = +band (advectFuel's boundary, engine/fluid/combustion.h).
  const double fuelBand = fire ? fireParams(scene).bandWidth : 0.0;
  const AdvectionScheme scheme = advectionScheme(scene.fluid);
  const double decay = scene.fluid.densityDecay;
  // Shells that bound the fluid: nothing is interpolated across them (advectCellScalarsVisible).
  const bool shells = !scene.shells.empty() && solidsBoundFluid(scene);
  if (shells) d.access.read<SolidShell>().read<ShellMotion>();
  auto b = std::make_shared<ScalarBuffers>();
  d.run = [=](World& w, const StepContext& ctx) {
    const FluidDomain& dom = w.require<FluidDomain>(fluid);
    const MacVelocity& vel = w.require<MacVelocity>(fluid);
    // Smoke density (absent in liquid scenes), temperature, and in fire scenes the reaction coordinate
    // and the fuel level set.
    SmokeDensity* smoke = w.get<SmokeDensity>(fluid);
    Fuel* fuel = fire ? &w.require<Fuel>(fluid) : nullptr;
    Array3f* q[4] = {&w.require<Temperature>(fluid).value, smoke ? &smoke->value : nullptr,
                     fuel ? &fuel->reaction : nullptr, fuel ? &fuel->phi : nullptr};
    const float outside[4] = {static_cast<float>(dom.ambientTemperature), 0.0f, 0.0f, float(fuelBand * dom.shape.dx)};
    std::array<CellScalarField, 4> fields;
    int n = 0;
    for (int f = 0; f < 4; ++f)
      if (q[f]) fields[n++] = CellScalarField{q[f], &b->out[f], &b->scratch[f], outside[f]};
    const std::span<const CellScalarField> span(fields.data(), std::size_t(n));
    advectCellScalars(dom.shape, vel.u, vel.v, vel.w, ctx.dt, scheme, span, b->departure);
    if (shells && closeShellFaces(w, dom.shape, b->shellFaces) > 0) {
      cellsNearClosedFaces(dom.shape, b->shellFaces, visibilityReach(vel.u, vel.v, vel.w, ctx.dt, dom.shape.dx),
                           b->nearShells, b->nearMask, b->nearScratch);
      advectCellScalarsVisible(dom.shape, vel.u, vel.v, vel.w, ctx.dt, b->shellFaces, b->nearShells, span);
    }
    // Copied back rather than swapped: a component's grid keeps its allocation for the whole run, so a
    // host's view of it (the Python module's numpy arrays) keeps showing the live values. One copy per
    // field per substep, small beside the advection.
    for (int f = 0; f < 4; ++f)
      if (q[f]) std::copy(b->out[f].data.begin(), b->out[f].data.end(), q[f]->data.begin());
    if (decay > 0 && smoke) relax(smoke->value, 0.0f, static_cast<float>(std::exp(-decay * ctx.dt)));
  };
  return d;
}

SystemDesc makeCoolingSystem(const SceneDef& scene, Entity fluid) {
  SystemDesc d;
  // The advection of temperature is part of advect_scalars; this is the Newtonian cooling toward ambient.
  d.name = "cool_temperature";
  const double cooling = scene.fluid.temperatureCooling;
  // Registered only when the scene cools (fluid.temperature_cooling > 0).
  d.access.read<FluidDomain>().write<Temperature>();
  d.run = [=](World& w, const StepContext& ctx) {
    const FluidDomain& dom = w.require<FluidDomain>(fluid);
    relax(w.require<Temperature>(fluid).value, static_cast<float>(dom.ambientTemperature),
          static_cast<float>(std::exp(-cooling * ctx.dt)));
  };
  return d;
}

}  // namespace mb
