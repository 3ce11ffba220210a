// Emission: smoke and fuel sources add to the fields inside their shapes (DESIGN.md part 2, sources).
// It runs first in the substep and also clears the divergence source, which later systems add to.
#include <algorithm>
#include <cstring>

#include "components/divergence_source.h"
#include "components/emitter.h"
#include "components/fluid_domain.h"
#include "components/fuel.h"
#include "components/liquid.h"
#include "components/mac_velocity.h"
#include "components/smoke_density.h"
#include "components/temperature.h"
#include "engine/core/parallel.h"
#include "engine/levelset/shape.h"
#include "systems/fluid_systems.h"

namespace mb {

namespace {

// Sets the six faces of each covered cell to the emitter's velocity: the source prescribes the flow it
// blows in, and the projection then makes the field around it divergence free.
void setFaceVelocity(const GridShape& g, const Emitter& em, MacVelocity& vel) {
  const Vec3f V = em.def.velocity.cast<float>();
  for (std::size_t n = 0; n < em.cells.size(); ++n) {
    if (em.cellPhi[n] > 0) continue;
    const std::uint32_t c = em.cells[n];
    const int i = c % g.nx, j = (c / g.nx) % g.ny, k = c / (g.nx * g.ny);
    vel.u(i, j, k) = vel.u(i + 1, j, k) = V.x();
    vel.v(i, j, k) = vel.v(i, j + 1, k) = V.y();
    vel.w(i, j, k) = vel.w(i, j, k + 1) = V.z();
  }
}

// Deletes the particle level set particles of sign `sign` inside `shape` (stable: the order of the others
// is kept, so it does not depend on the thread count).
void deleteParticlesInside(const ShapeDef& shape, int sign, ParticleSet& ps) {
  Vec3d lo, hi;
  shapeBounds(shape, lo, hi);
  std::size_t marked = 0;
  for (std::size_t i = 0; i < ps.size(); ++i) {
    if (ps.sign[i] != sign || ps.removed[i]) continue;
    const Vec3d x = ps.position[i].cast<double>();
    if ((x.array() < lo.array()).any() || (x.array() > hi.array()).any()) continue;
    if (signedDistance(shape, x) < 0) { ps.removed[i] = 1; ++marked; }
  }
  if (marked) compactRemovedParticles(ps);
}

}  // namespace

SystemDesc makeEmissionSystem(const SceneDef&, Entity fluid) {
  SystemDesc d;
  d.name = "emission";
  d.access.read<Emitter>().read<FluidDomain>().write<SmokeDensity>().write<Temperature>().write<Fuel>()
      .write<LiquidLevelSet>().write<LiquidParticles>()
      .write<MacVelocity>().write<DivergenceSource>();
  d.run = [fluid](World& w, const StepContext& ctx) {
    const GridShape& g = w.require<FluidDomain>(fluid).shape;
    auto& div = w.require<DivergenceSource>(fluid).value;
    std::fill(div.data.begin(), div.data.end(), 0.0f);
    SmokeDensity* smoke = w.get<SmokeDensity>(fluid);  // absent in liquid scenes
    auto& temp = w.require<Temperature>(fluid).value;
    auto& vel = w.require<MacVelocity>(fluid);
    Fuel* fuel = w.get<Fuel>(fluid);
    LiquidLevelSet* liquid = w.get<LiquidLevelSet>(fluid);
    LiquidParticles* particles = w.get<LiquidParticles>(fluid);
    // Emitters are applied one after another in entity order (they may overlap); each is parallel inside.
    for (const Emitter& em : w.all<Emitter>()) {
      const SourceDef& s = em.def;
      if (ctx.time < s.start || ctx.time >= s.end || em.cells.empty()) continue;
      const float T = static_cast<float>(s.temperature);
      if (s.kind == SourceKind::Smoke && smoke) {
        auto& density = smoke->value;
        const float add = static_cast<float>(s.rate * ctx.dt);
        parallelBlocks(em.cells.size(), 4096, [&](std::size_t lo, std::size_t hi) {
          for (std::size_t n = lo; n < hi; ++n) {
            if (em.cellPhi[n] > 0) continue;
            const std::uint32_t c = em.cells[n];
            density.data[c] += add;
            temp.data[c] = T;
          }
        });
      } else if (s.kind == SourceKind::Liquid && liquid) {
        // Inflow (the paper's stream of hot water, Fig. 8-9): CSG union of the shape into the liquid, which
        // takes the source's temperature; the faces below take its velocity.
        parallelBlocks(em.cells.size(), 4096, [&](std::size_t lo, std::size_t hi) {
          for (std::size_t n = lo; n < hi; ++n) {
            const std::uint32_t c = em.cells[n];
            liquid->phi.data[c] = std::min(liquid->phi.data[c], em.cellPhi[n]);
            if (em.cellPhi[n] <= 0) temp.data[c] = T;
          }
        });
        // Air particles inside the new liquid would count as escaped and carve it out again at the next
        // correction (Enright et al. 2002 section 3.3): they go.
        if (particles) deleteParticlesInside(s.shape, +1, particles->set);
      } else if (s.kind == SourceKind::Sink && liquid) {
        // Outflow: CSG difference, the shape becomes air, and its liquid particles go with it.
        parallelBlocks(em.cells.size(), 4096, [&](std::size_t lo, std::size_t hi) {
          for (std::size_t n = lo; n < hi; ++n) {
            const std::uint32_t c = em.cells[n];
            liquid->phi.data[c] = std::max(liquid->phi.data[c], -em.cellPhi[n]);
          }
        });
        if (particles) deleteParticlesInside(s.shape, -1, particles->set);
        continue;
      } else if (s.kind == SourceKind::Fuel && fuel) {
        // Gaseous fuel enters as a volume rate spread over the source: div u = rate / V inside
        // (the divergence-source mechanism of the paper's section VII), and the blue core takes the
        // source's shape by CSG union.
        const float s_div = static_cast<float>(s.rate / em.coveredVolume);
        parallelBlocks(em.cells.size(), 4096, [&](std::size_t lo, std::size_t hi) {
          for (std::size_t n = lo; n < hi; ++n) {
            const std::uint32_t c = em.cells[n];
            fuel->phi.data[c] = std::min(fuel->phi.data[c], em.cellPhi[n]);
            if (em.cellPhi[n] > 0) continue;
            fuel->reaction.data[c] = 1.0f;
            div.data[c] += s_div;
            temp.data[c] = T;
          }
        });
      }
      if (s.velocity.squaredNorm() > 0) setFaceVelocity(g, em, vel);
    }
  };
  return d;
}

}  // namespace mb
