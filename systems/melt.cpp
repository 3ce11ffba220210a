// Melting into liquid (paper section VI, Fig. 11): the particles a solid holds leave it as the material
// level set passes them and join the liquid as removed particles, placed and moving as the embedded
// points of the solid they were.
#include <memory>

#include "components/liquid.h"
#include "components/material_level_set.h"
#include "components/melt_particles.h"
#include "components/solid_mesh.h"
#include "components/solid_motion.h"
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

SystemDesc makeMeltReleaseSystem(const SceneDef&, Entity fluid) {
  SystemDesc d;
  d.name = "melt_release";
  // Between solid_level_set (the new phi) and remesh: the mesh and motion are still those the particles
  // were embedded in, so each leaves from where the solid carried it.
  d.access.read<MaterialLevelSet>().read<SolidMesh>().read<SolidMotion>().write<MeltParticles>().write<SprayParticles>();
  auto b = std::make_shared<MeltBuffers>();
  d.run = [b, fluid](World& w, const StepContext&) {
    RemovedParticles& spray = w.require<SprayParticles>(fluid).set;
    auto& all = w.all<MeltParticles>();
    const auto& owners = w.owners<MeltParticles>();
    if (b->locators.size() < all.size()) {
      b->locators.resize(all.size());
      b->version.resize(all.size(), 0);
    }
    for (std::size_t s = 0; s < all.size(); ++s) {
      MeltParticles& mp = all[s];
      const MaterialLevelSet& ls = w.require<MaterialLevelSet>(owners[s]);
      if (!mp.index.valid || mp.index.indexedSize != mp.set.size()) {
        indexMeltParticles(ls.phi, ls.lattice, mp.set, mp.index);
        mp.holes = 0;
        for (float r : mp.set.radius) mp.holes += r < 0;
      }
      b->escaped.clear();
      findEscapedMeltParticles(ls.phi, ls.lattice, mp.set, mp.index, b->scan, b->escaped);
      if (b->escaped.empty()) continue;
      const SolidMesh& sm = w.require<SolidMesh>(owners[s]);
      const SolidMotion* motion = w.get<SolidMotion>(owners[s]);
      if (b->version[s] != sm.version + 1 || b->locators[s].mesh() != &sm.mesh) {
        b->locators[s].build(sm.mesh, ls.lattice.unitsPerCell());
        b->version[s] = sm.version + 1;
      }
      // Serial, in particle order: the spray's order is the same at any thread count.
      for (const std::uint32_t i : b->escaped) {
        Vec3d x, v;
        embeddedPointInWorld(sm, motion, b->locators[s], ls.lattice, mp.set.position[i].cast<double>(), x, v);
        spray.push(x.cast<float>(), v.cast<float>(), mp.set.radius[i]);
        mp.set.radius[i] = -1.0f;
      }
      mp.released.at(0) += std::int64_t(b->escaped.size());
      mp.holes += b->escaped.size();
      if (mp.holes >= kMinHolesToCompact && 4 * mp.holes >= mp.set.size()) {
        compactMeltParticles(ls.phi, ls.lattice, mp.set, mp.index);
        mp.holes = 0;
      }
    }
  };
  return d;
}

}  // namespace mb
