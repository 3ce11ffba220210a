// Melting into liquid (paper section VI, Fig. 11): the particles a solid holds leave it as the material
// level set passes them and join the liquid as removed particles, placed and moving as the embedded
// points of the solid they were.
#include <algorithm>
#include <cmath>
#include <memory>

#include "components/fluid_domain.h"
#include "components/liquid.h"
#include "components/material_level_set.h"
#include "components/melt_particles.h"
#include "components/solid_mesh.h"
#include "components/solid_motion.h"
#include "components/temperature.h"
#include "engine/mesh/tet_locator.h"
#include "systems/liquid_systems.h"
#include "systems/solid_systems.h"

namespace mb {

namespace {

// Compact once this many slots are holes and they are a quarter of the arrays: each compaction moves
// the live particles once, after at least a quarter of them have left, so its cost per particle that
// leaves stays bounded and steps without releases pay nothing.
constexpr std::size_t kMinHolesToCompact = 4096;

struct MeltBuffers {
  std::vector<TetLocator> locators;         // per solid, for the mesh of `version`
  std::vector<std::uint64_t> version;       // SolidMesh::version the locator was built for (+1; 0: none)
  std::vector<std::uint32_t> escaped;
  MeltScanWorkspace scan;
};

// Volumetric heat capacities (J/(m^3 K)) of the fluid's cells, for the latent heat.
struct FluidHeat {
  double liquid = 0, gas = 0;
};

// Latent heat (beyond the paper; SolidDef::latentHeat) of what melted at one point of the front: `energy`
// (L rho_s times the volume the point lost) comes out of the fluid around `x`, the world point one cell
// outside the surface there (the point the solid's heat exchange reads, solid_heat), shared among the
// eight cells of that reading's trilinear stencil by its weights, so the melt cools the water its nodes
// then see. A cell gives heat down to the solid's melting temperature only: liquid beside ice does not
// cool below it without freezing. Returns the energy the cells could not give.
double takeLatentHeat(const GridShape& g, const FluidHeat& heat, const Array3f* liquidPhi, const Vec3d& x,
                      double energy, double floorTemperature, Array3f& T) {
  const int n[3] = {g.nx, g.ny, g.nz};
  int lo[3], hi[3];
  double t[3];
  for (int a = 0; a < 3; ++a) {  // the stencil of sampleCells: cell centres, clamped to their box
    const double f = std::clamp((x[a] - g.origin[a]) / g.dx - 0.5, 0.0, double(n[a] - 1));
    lo[a] = int(std::floor(f));
    hi[a] = std::min(lo[a] + 1, n[a] - 1);
    t[a] = f - lo[a];
  }
  const double cell = g.dx * g.dx * g.dx;
  double unmet = 0;
  for (int c = 0; c < 8; ++c) {
    const int i = c & 1 ? hi[0] : lo[0], j = c & 2 ? hi[1] : lo[1], k = c & 4 ? hi[2] : lo[2];
    const double w = (c & 1 ? t[0] : 1 - t[0]) * (c & 2 ? t[1] : 1 - t[1]) * (c & 4 ? t[2] : 1 - t[2]);
    if (w <= 0) continue;
    const bool liquid = liquidPhi && (*liquidPhi)(i, j, k) < 0.0f;
    const double capacity = (liquid ? heat.liquid : heat.gas) * cell;  // J/K
    float& temp = T(i, j, k);
    // Heat comes out down to the floor only; where the front came back (energy < 0) it goes in.
    double give = w * energy / capacity;
    if (give > 0) give = std::min(give, std::max(0.0, double(temp) - floorTemperature));
    temp = float(double(temp) - give);
    unmet += w * energy - give * capacity;
  }
  return unmet;
}

}  // namespace

// World position and velocity of material point X of a solid, as the embedded point of its mesh.
void embeddedPointInWorld(const SolidMesh& sm, const SolidMotion* m, const TetLocator& loc, const BccLattice& lat,
                          const Vec3d& X, Vec3d& x, Vec3d& v) {
  if (m && !m->rigid.empty()) {
    const SolidPlacement p = rigidPlacement(m->rigid);
    const Vec3d arm = p.q * (X - p.c);
    x = p.x + arm;
    v = p.v + p.omega.cross(arm);
    return;
  }
  if (!m || m->x.size() != 3 * sm.mesh.nodeCount() || m->v.size() != m->x.size()) {
    x = X;  // kinematic: world = material, at rest
    v = Vec3d::Zero();
    return;
  }
  const TetLocator::Hit h = loc.locate((X - lat.origin) / lat.unit(), 4);
  if (h.element < 0) {  // nothing of the mesh near it: where it was made, at rest
    x = X;
    v = Vec3d::Zero();
    return;
  }
  x = v = Vec3d::Zero();
  const auto& t = sm.mesh.tets[std::size_t(h.element)];
  for (int a = 0; a < 4; ++a) {
    const std::size_t n = std::size_t(t[a]);
    x += h.weights[a] * Vec3d(m->x[3 * n], m->x[3 * n + 1], m->x[3 * n + 2]);
    v += h.weights[a] * Vec3d(m->v[3 * n], m->v[3 * n + 1], m->v[3 * n + 2]);
  }
}

void createMeltEntities(World& world, const SceneDef& scene) {
  if (!scene.liquid || !scene.liquid->particles) return;
  const ParticleLevelSetOptions opt = liquidParticleOptions(*scene.liquid);
  const GridShape g = scene.fluid.shape();
  const auto& owners = world.owners<MaterialLevelSet>();
  for (std::size_t s = 0; s < owners.size(); ++s) {
    const MaterialLevelSet& ls = world.require<MaterialLevelSet>(owners[s]);
    if (!ls.def.makesLiquid()) continue;
    MeltParticles mp;
    seedMeltParticles(ls.phi, ls.lattice, g, opt, std::uint64_t(s), mp.set);
    mp.particleVolume = g.dx * g.dx * g.dx / double(std::max(1, opt.particlesPerCell));
    indexMeltParticles(ls.phi, ls.lattice, mp.set, mp.index);
    world.add(owners[s], std::move(mp));
  }
}

SystemDesc makeMeltReleaseSystem(const SceneDef& scene, Entity fluid, std::shared_ptr<std::vector<MeltedPoints>> melted) {
  SystemDesc d;
  d.name = "melt_release";
  // Between solid_level_set (the new phi) and remesh: the mesh and motion are still those the particles
  // were embedded in, so each leaves from where the solid carried it.
  d.access.read<MaterialLevelSet>().read<SolidMesh>().read<SolidMotion>().write<MeltParticles>().write<SprayParticles>();
  const bool latent = std::any_of(scene.solids.begin(), scene.solids.end(), [](const SolidDef& so) { return so.latentHeat > 0; });
  FluidHeat heat;
  if (latent) {
    d.access.read<FluidDomain>().read<LiquidLevelSet>().write<Temperature>();
    const std::optional<LiquidDef> liquid = resolvedLiquid(scene);
    heat.liquid = liquid ? liquid->density * liquid->specificHeat : 0.0;
    heat.gas = scene.fluid.density * scene.fluid.specificHeat;
  }
  auto b = std::make_shared<MeltBuffers>();
  d.run = [b, fluid, heat, melted](World& w, const StepContext&) {
    RemovedParticles& spray = w.require<SprayParticles>(fluid).set;
    auto& sets = w.all<MaterialLevelSet>();
    const auto& owners = w.owners<MaterialLevelSet>();
    if (b->locators.size() < sets.size()) {
      b->locators.resize(sets.size());
      b->version.resize(sets.size(), 0);
    }
    for (std::size_t s = 0; s < sets.size(); ++s) {
      MeltParticles* mp = w.get<MeltParticles>(owners[s]);
      if (!mp) continue;
      const MaterialLevelSet& ls = sets[s];
      if (!mp->index.valid || mp->index.indexedSize != mp->set.size()) {
        indexMeltParticles(ls.phi, ls.lattice, mp->set, mp->index);
        mp->holes = 0;
        for (float r : mp->set.radius) mp->holes += r < 0;
      }
      b->escaped.clear();
      findEscapedMeltParticles(ls.phi, ls.lattice, mp->set, mp->index, b->scan, b->escaped);
      const MeltedPoints* front = s < melted->size() && !(*melted)[s].point.empty() ? &(*melted)[s] : nullptr;
      if (b->escaped.empty() && !front) continue;
      const SolidMesh& sm = w.require<SolidMesh>(owners[s]);
      const SolidMotion* motion = w.get<SolidMotion>(owners[s]);
      if (b->version[s] != sm.version + 1 || b->locators[s].mesh() != &sm.mesh) {
        b->locators[s].build(sm.mesh, ls.lattice.unitsPerCell());
        b->version[s] = sm.version + 1;
      }
      // Serial, in particle order: the spray's order is the same at any thread count.
      for (const std::uint32_t i : b->escaped) {
        Vec3d x, v;
        embeddedPointInWorld(sm, motion, b->locators[s], ls.lattice, mp->set.position[i].cast<double>(), x, v);
        spray.push(x.cast<float>(), v.cast<float>(), mp->set.radius[i]);
        mp->set.radius[i] = -1.0f;
      }
      mp->released.at(0) += std::int64_t(b->escaped.size());
      mp->holes += b->escaped.size();
      if (mp->holes >= kMinHolesToCompact && 4 * mp->holes >= mp->set.size()) {
        compactMeltParticles(ls.phi, ls.lattice, mp->set, mp->index);
        mp->holes = 0;
      }
      // Latent heat where the front passed (solid_level_set's points, in point order: the same at any
      // thread count): L rho_s times the volume each point lost, from the fluid one cell outside it.
      if (front && heat.liquid + heat.gas > 0) {
        const GridShape& g = w.require<FluidDomain>(fluid).shape;
        Array3f& T = w.require<Temperature>(fluid).value;
        const LiquidLevelSet* liquid = w.get<LiquidLevelSet>(fluid);
        const double perVolume = ls.def.latentHeat * ls.def.dynamics.density;  // J/m^3
        for (std::size_t n = 0; n < front->point.size(); ++n) {
          const Vec3i& l = front->point[n];
          const Vec3d out = materialPointOneCellOut(ls.phi, l, ls.lattice.position(l), front->phi[n], g.dx);
          Vec3d x, v;
          embeddedPointInWorld(sm, motion, b->locators[s], ls.lattice, out, x, v);
          const double energy = perVolume * front->volume[n];
          const double unmet = takeLatentHeat(g, heat, liquid ? &liquid->phi : nullptr, x, energy, ls.def.meltTemperature, T);
          mp->latentHeat.at(0) += energy - unmet;
          mp->latentHeat.at(1) += unmet;
        }
      }
    }
  };
  return d;
}

}  // namespace mb
