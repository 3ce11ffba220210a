// Solids in material space (paper section IV): the level set lives on the finest BCC lattice points as
// a sparse narrow band, evolves there, and the red-green mesh and its embedded surface are rebuilt from it.
#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>

#include "components/material_level_set.h"
#include "components/solid_mesh.h"
#include "components/solid_motion.h"
#include "engine/core/parallel.h"
#include "engine/levelset/shape.h"
#include "engine/mesh/material_grid.h"
#include "engine/mesh/node_transfer.h"
#include "systems/solid_systems.h"

namespace mb {

namespace {

// The procedural heat source at a world point (the paper's Fig. 10: hot near the table).
inline bool inHotBand(const SolidDef& d, const Vec3d& x) { return x.y() < d.hotBandHeight; }

}  // namespace

Vec3d solidNodeWorld(const SolidMesh& sm, const SolidMotion* motion, std::size_t i) {
  const Vec3d X = sm.mesh.nodeMaterial[i].cast<double>();
  if (!motion) return X;
  if (!motion->rigid.empty()) {
    const SolidPlacement p = rigidPlacement(motion->rigid);
    return p.x + p.q * (X - p.c);
  }
  if (motion->x.size() == 3 * sm.mesh.nodeCount()) return Vec3d(motion->x[3 * i], motion->x[3 * i + 1], motion->x[3 * i + 2]);
  return X;
}

namespace {

// Normal speed of the melting front at temperature T (paper section IX: linear in temperature).
inline double meltSpeed(const SolidDef& d, double T) {
  return d.meltRate + d.meltCoefficient * std::max(0.0, T - d.meltTemperature);
}

// Buffers of one solid's level-set evolution, allocated on first use.
struct EvolveBuffers {
  MaterialGridWorkspace ws;
  std::vector<float> temperature, speed, old;
  MaterialGrid before;  // phi at the start of the substep (latent heat)
};

// The lattice points whose solid fraction f = clamp(1/2 - phi/unit, 0, 1) changed between `before` and
// ls.phi, with the volume each lost, (f_before - f_now) unit^3: the level set's own measure of what melted
// there this substep. The band's tiles can change with a step (a point without a tile is at the
// background, beyond the clamp), so points are matched by lattice coordinate: those of the new tiles, then
// those of old tiles that are gone; each list in point order.
void meltedPoints(const MaterialLevelSet& ls, const MaterialGrid& before, MeltedPoints& out) {
  const MaterialGrid& g = ls.phi;
  const double unit = ls.lattice.unit(), cell = unit * unit * unit;
  auto fraction = [unit](float phi) { return std::clamp(0.5 - double(phi) / unit, 0.0, 1.0); };
  auto add = [&](const Vec3i& l, float was, float now) {
    if (was == now) return;
    const double dv = (fraction(was) - fraction(now)) * cell;
    if (dv == 0) return;
    out.point.push_back(l);
    out.phi.push_back(now);
    out.volume.push_back(dv);
  };
  for (std::size_t i = 0; i < g.values.size(); ++i) {
    const Vec3i l = g.pointCoord(i);
    if (g.inBox(l)) add(l, before.at(l), g.values[i]);
  }
  for (std::size_t i = 0; i < before.values.size(); ++i) {
    const Vec3i l = before.pointCoord(i);
    if (before.inBox(l) && g.find(l) < 0) add(l, before.values[i], g.at(l));
  }
}

// CSG union with the region that does not melt: phi = min(phi, max(phi0, keep)), phi0 the solid at t = 0,
// on the band points (outside the band both are beyond the clamp, where the union keeps the sign).
void keepFixedRegion(MaterialLevelSet& ls) {
  if (!ls.def.keep) return;
  MaterialGrid& g = ls.phi;
  const float bg = g.background;
  parallelBlocks(g.values.size(), MaterialGrid::kTilePoints, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t i = lo; i < hi; ++i) {
      const Vec3i l = g.pointCoord(i);
      if (!g.inBox(l)) continue;
      const Vec3d x = ls.lattice.position(l);
      const double k = std::max(signedDistance(ls.def.shape, x), signedDistance(*ls.def.keep, x));
      g.values[i] = std::min(g.values[i], std::clamp(static_cast<float>(k), -bg, bg));
    }
  });
}

// The embedded surface, its world positions and volume, from the mesh as it is.
void extractSurface(SolidMesh& sm) {
  sm.world = sm.mesh.nodeMaterial;  // kinematic solid: world = material
  sm.surface = marchingTetrahedra(sm.mesh, sm.mesh.nodePhi);
  // Each surface vertex follows the mesh through its barycentric weights in its element.
  sm.surfaceWorld.resize(sm.surface.vertices.size());
  for (std::size_t v = 0; v < sm.surface.vertices.size(); ++v) {
    const auto& t = sm.mesh.tets[sm.surface.vertexElement[v]];
    const auto& b = sm.surface.vertexBary[v];
    sm.surfaceWorld[v] = sm.world[t[0]] * b[0] + sm.world[t[1]] * b[1] + sm.world[t[2]] * b[2] + sm.world[t[3]] * b[3];
  }
  sm.volume = enclosedVolume(sm.surfaceWorld, sm.surface.triangles);
}

// Mesh nodes are lattice points, so phi is copied from the band, never interpolated.
void buildMesh(const MaterialLevelSet& ls, TetMesher& mesher, TetMesh& out) {
  const double unit = ls.lattice.unit();
  const Vec3d origin = ls.lattice.origin;
  auto phiAt = [&](const Vec3d& p) -> double {
    const Vec3d q = (p - origin) / unit;
    return ls.phi.atClamped(Vec3i(int(std::lround(q.x())), int(std::lround(q.y())), int(std::lround(q.z()))));
  };
  mesher.build(ls.lattice, phiAt, TetRefineParams{}, out);
}

// Builds the mesh from phi and carries the nodal data of the old mesh over by the node transfer
// (surviving nodes copy and keep their id, new nodes interpolate along their parent edge and take fresh
// ids); the heat source then holds the nodes below its height at its temperature.
// A deformable solid's node positions and velocities follow the same transfer (paper section III: world
// position and velocity are interpolated to new nodes); its elements' rotations start afresh.
void remesh(const MaterialLevelSet& ls, TetMesher& mesher, SolidMesh& sm, float defaultTemperature, TetMesh& next,
            SolidMotion* motion) {
  buildMesh(ls, mesher, next);
  NodeTransfer tr;
  transferNodalData(sm.mesh, next, defaultTemperature, sm.temperature, sm.reaction, &sm.nodeId, &sm.nextNodeId.at(0), &tr);
  if (motion && !motion->x.empty() && tr.nodeCount() == next.nodeCount()) {
    std::vector<Vec3d> material(next.nodeCount());
    for (std::size_t i = 0; i < material.size(); ++i) material[i] = next.nodeMaterial[i].cast<double>();
    transferMotion(tr, material, motion->x, motion->v);
    motion->rotation.clear();
  }
  std::swap(sm.mesh, next);
  ++sm.version;
  if (std::isfinite(ls.def.hotBandHeight))
    for (std::size_t i = 0; i < sm.mesh.nodeCount(); ++i)
      if (inHotBand(ls.def, solidNodeWorld(sm, motion, i)))
        sm.temperature[i] = static_cast<float>(ls.def.hotBandTemperature);
  sm.nodeKeys.resize(sm.mesh.nodeCount());
  for (std::size_t i = 0; i < sm.mesh.nodeCount(); ++i) sm.nodeKeys[i] = std::int64_t(latticeKey(sm.mesh.nodeLattice[i]));
  extractSurface(sm);
}

// After a checkpoint load the nodal arrays are those of the mesh built from the loaded phi at the end
// of the last step (the mesh is a deterministic function of phi): rebuild it and check that it is.
void rebuildAfterLoad(const MaterialLevelSet& ls, TetMesher& mesher, SolidMesh& sm) {
  buildMesh(ls, mesher, sm.mesh);
  ++sm.version;
  if (sm.stale() || sm.temperature.size() != sm.mesh.nodeCount() || sm.reaction.size() != sm.mesh.nodeCount() ||
      sm.nodeId.size() != sm.mesh.nodeCount() || sm.nextNodeId.size() != 1)
    throw std::runtime_error("solid mesh: the loaded nodes do not match the mesh of the loaded level set");
  extractSurface(sm);
}

// After a load the nodes may match the loaded level set while their phi does not (a mesh whose node set
// did not change since it was built keeps the nodePhi it was built with): take phi from the level set and
// extract the surface again. In a running simulation they always match here (the remesh used this phi).
void refreshAfterLoad(const MaterialLevelSet& ls, TetMesher& mesher, SolidMesh& sm) {
  if (sm.stale()) {
    rebuildAfterLoad(ls, mesher, sm);
    return;
  }
  bool changed = false;
  for (std::size_t i = 0; i < sm.mesh.nodeCount(); ++i) {
    const float v = ls.phi.atClamped(sm.mesh.nodeLattice[i]);
    if (v != sm.mesh.nodePhi[i]) {
      sm.mesh.nodePhi[i] = v;
      changed = true;
    }
  }
  if (!changed) return;
  ++sm.version;
  extractSurface(sm);
}

// Band half-width: the mesher compares |phi| with h0 (coarse culling) and h_l <= h0 (refinement), so
// phi must be exact below h0; a few lattice units more keep the WENO5 stencils of the front (3 points)
// and the constant-rate margin inside the exact region.
float bandWidth(const BccLattice& lat) { return static_cast<float>(lat.h0 + 4 * lat.unit()); }
// Constant-rate melting re-sweeps the band once phi has risen this much (values below
// background - shift are still exact; background - 2 units > h0 keeps the mesher's region exact).
double shiftMargin(const BccLattice& lat) { return 2 * lat.unit(); }
// Fill layers beyond the mesh (see solid_level_set) and fast-sweeping rounds per reinitialisation: the
// band is a few tiles thick and its characteristics nearly straight, so one round of the 8 orderings
// reaches every point of it (the melting tests keep their tolerances with one round; a round costs
// about as much as the WENO5 step).
constexpr int kExtrapolationLayers = 4;
constexpr int kSweepRounds = 1;

}  // namespace

void createSolidEntities(World& world, const SceneDef& scene) {
  for (const SolidDef& def : scene.solids) {
    Vec3d lo, hi;
    shapeBounds(def.shape, lo, hi);
    MaterialLevelSet ls;
    ls.lattice = bccLatticeAround(lo, hi, def.latticeSpacing, def.refinementLevels);
    ls.def = def;
    const int n = ls.lattice.unitsPerCell();
    const Vec3i pts = ls.lattice.cells * n + Vec3i::Ones();
    const ShapeDef shape = def.shape;
    const BccLattice lat = ls.lattice;
    buildMaterialGrid(pts, lat.unit(), bandWidth(lat),
                      [&](const Vec3i& l) { return signedDistance(shape, lat.position(l)); }, ls.phi);
    SolidMesh sm;
    TetMesher mesher;
    TetMesh scratch;
    remesh(ls, mesher, sm, static_cast<float>(def.temperature), scratch, nullptr);
    const Entity e = world.create(def.name);
    world.add(e, std::move(ls));
    world.add(e, std::move(sm));
  }
}

void registerSolidSystems(Schedule& schedule, const SceneDef& scene, Entity fluid) {
  if (scene.solids.empty()) return;
  // One mesher per solid, shared by both systems (which the schedule orders, never run at once), and
  // whether the level set changed this substep: a solid that does not melt keeps its mesh.
  auto meshers = std::make_shared<std::vector<TetMesher>>(scene.solids.size());
  auto dirty = std::make_shared<std::vector<std::uint8_t>>(scene.solids.size(), 0);
  // Where each solid's front passed this substep, for its latent heat (melt_release takes it from the fluid).
  auto melted = std::make_shared<std::vector<MeltedPoints>>(scene.solids.size());
  bool heat = false;
  for (const SolidDef& s : scene.solids) heat = heat || s.exchangesHeat();
  if (heat)
    schedule.add(makeSolidHeatSystem(scene, fluid, [meshers](const MaterialLevelSet& ls, SolidMesh& sm, std::size_t s) {
      refreshAfterLoad(ls, (*meshers)[s], sm);
    }));
  {
    SystemDesc d;
    d.name = "solid_level_set";
    // SolidMesh: its nodal temperature gives the melting speed; it is written only to rebuild the mesh
    // after a checkpoint load.
    d.access.write<MaterialLevelSet>().write<SolidMesh>();
    // Constant-rate melting (the paper's Fig. 7): phi rises uniformly, so a distance function stays one
    // and the front moves inward at the rate; the band is re-swept from its exact part every few units.
    // A temperature-driven speed (paper section IX) comes from the nodal temperature, filled onto the
    // band (nodes copy, elements interpolate, the rest extrapolated), and moves the front along the
    // normal (phi_t = S |grad phi|, WENO5 Godunov), followed by reinitialisation. Either way phi never
    // decreases: the solid only loses material.
    auto buffers = std::make_shared<std::vector<EvolveBuffers>>(scene.solids.size());
    d.run = [buffers, meshers, dirty, melted](World& w, const StepContext& ctx) {
      auto& sets = w.all<MaterialLevelSet>();
      const auto& owners = w.owners<MaterialLevelSet>();
      for (std::size_t s = 0; s < sets.size(); ++s) {
        MaterialLevelSet& ls = sets[s];
        SolidMesh& sm = w.require<SolidMesh>(owners[s]);
        refreshAfterLoad(ls, (*meshers)[s], sm);
        const SolidDef& def = ls.def;
        EvolveBuffers& b = (*buffers)[s];
        const double unit = ls.lattice.unit();
        (*melted)[s].clear();
        if (def.latentHeat > 0) b.before = ls.phi;
        if (def.meltCoefficient == 0) {
          const float add = static_cast<float>(def.meltRate * ctx.dt);
          if (add <= 0) continue;
          (*dirty)[s] = 1;
          shiftBand(ls.phi, add);
          ls.shift.at(0) += add;
          if (ls.shift[0] >= shiftMargin(ls.lattice)) {
            reinitializeBand(ls.phi, unit, b.ws, static_cast<float>(ls.phi.background - ls.shift[0]), kSweepRounds);
            ls.shift[0] = 0;
          }
          keepFixedRegion(ls);
          if (def.latentHeat > 0) meltedPoints(ls, b.before, (*melted)[s]);
          continue;
        }
        // Extrapolation beyond the mesh only matters within the WENO5 stencils of the front (3 points)
        // and the reinitialisation's sub-cell crossings next to it: a few layers, then the initial temperature.
        (*dirty)[s] = 1;
        fillBandFromMesh(ls.phi, sm.mesh, sm.temperature, static_cast<float>(def.temperature), b.temperature, b.ws,
                         kExtrapolationLayers);
        b.speed.resize(b.temperature.size());
        parallelBlocks(b.speed.size(), std::size_t(1) << 15, [&](std::size_t lo, std::size_t hi) {
          for (std::size_t i = lo; i < hi; ++i) b.speed[i] = static_cast<float>(meltSpeed(def, b.temperature[i]));
        });
        b.old = ls.phi.values;
        evolveBandNormalSpeed(ls.phi, b.speed, unit, ctx.dt, b.ws);
        for (std::size_t i = 0; i < b.old.size(); ++i) ls.phi.values[i] = std::max(ls.phi.values[i], b.old[i]);
        // The points within 1.5 units of the front keep their values (the motion just gave them): re-estimating
        // them from per-axis crossings (keepBelow 0) rounds a cube's edges and corners by about a unit at the
        // first step, which the melt then counts as melted (a 10-unit cube lost 5.7% in its first substep at
        // 0.6 mm/s, where the front moved 0.001 units). 1.5 rather than 1: a face on the lattice has points
        // exactly a unit away, which re-swept moved the first mesh's surface (-2.5% at refinement 1).
        reinitializeBand(ls.phi, unit, b.ws, static_cast<float>(1.5 * unit), kSweepRounds);
        ls.shift.at(0) = 0;
        keepFixedRegion(ls);
        if (def.latentHeat > 0) meltedPoints(ls, b.before, (*melted)[s]);
      }
    };
    schedule.add(std::move(d));
  }
  bool melt = false;
  for (const SolidDef& s : scene.solids) melt = melt || s.makesLiquid();
  if (melt && scene.liquid && scene.liquid->particles) schedule.add(makeMeltReleaseSystem(scene, fluid, melted));
  {
    SystemDesc d;
    d.name = "remesh";
    d.access.read<MaterialLevelSet>().write<SolidMesh>().write<SolidMotion>();
    std::vector<float> temps;
    for (const auto& s : scene.solids) temps.push_back(static_cast<float>(s.temperature));
    auto scratch = std::make_shared<std::vector<TetMesh>>(scene.solids.size());
    d.run = [meshers, temps, scratch, dirty](World& w, const StepContext&) {
      auto& sets = w.all<MaterialLevelSet>();
      const auto& owners = w.owners<MaterialLevelSet>();
      for (std::size_t i = 0; i < sets.size(); ++i) {
        if (!(*dirty)[i]) continue;
        (*dirty)[i] = 0;
        remesh(sets[i], (*meshers)[i], w.require<SolidMesh>(owners[i]), temps[i], (*scratch)[i], w.get<SolidMotion>(owners[i]));
      }
    };
    schedule.add(std::move(d));
  }
}

}  // namespace mb
