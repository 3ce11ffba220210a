// Thin shells in material space (paper section III): a sheet's level set on the BCS lattice points,
// a burnt-away region that only grows, and the red-green triangle mesh rebuilt from it whenever it changes.
#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>
#include <stdexcept>

#include "components/shell.h"
#include "components/solid_motion.h"
#include "engine/fluid/burning.h"
#include "engine/core/parallel.h"
#include "systems/solid_systems.h"

namespace mb {

namespace {

// Unburnt sheet sits this many coarse squares inside its burning level set (below).
constexpr double kBurnPhiScale = 1.5;

// The sheet (a rectangle centred on the material origin) minus what has burnt, with the fixed region
// that does not burn unioned back: phi = max(rectangle, min(burnt, keep)).
// - A shell with combustion (paper section IX): burnt = phi = Y - Ymax at the point, as a length,
//   (Y - Ymax) / Ymax * 1.5 h0. The zero set is Y = Ymax, where the reaction completes; unburnt sheet
//   lies 1.5 coarse squares inside, so the red-green mesh refines toward the front as the reaction nears
//   completion (the refinement band is h at each level). Inside `keep` the sheet does not burn, and its
//   boundary there is keep's own distance, so the region keeps its area exactly (Fig. 12).
// - Otherwise a procedural disc: burnt = radius - |x - burnPoint|, radius = burnSpeed * (t - burnStart).
double shellPhi(const ShellDef& d, const Vec2d& x, double t, float reaction) {
  const Vec2d q = x.cwiseAbs() - Vec2d(0.5 * d.width, 0.5 * d.height);
  const double rect = q.cwiseMax(0.0).norm() + std::min(q.maxCoeff(), 0.0);
  const double keep = d.keep ? signedDistance(*d.keep, Vec3d(x.x(), x.y(), 0)) : std::numeric_limits<double>::infinity();
  double burnt;
  if (d.combustion) {
    const double yMax = d.combustion->yMax;
    burnt = keep < 0 ? std::numeric_limits<double>::infinity()
                     : (double(reaction) - yMax) / yMax * kBurnPhiScale * d.latticeSpacing;
  } else {
    const double radius = d.burnSpeed * (t - d.burnStart);
    burnt = radius <= 0 ? -std::numeric_limits<double>::infinity()
                        : radius - (x - Vec2d(d.burnPoint.x(), d.burnPoint.y())).norm();
  }
  return std::max(rect, std::min(burnt, keep));
}


// `burning` (the reaction of a shell with combustion) or null.
void fillPhi(ShellLevelSet& ls, double t, const ShellBurning* burning) {
  const int nx = ls.phi.nx, ny = ls.phi.ny;
  parallelBlocks(std::size_t(ny), 8, [&](std::size_t j0, std::size_t j1) {
    for (int j = int(j0); j < int(j1); ++j)
      for (int i = 0; i < nx; ++i) {
        float& p = ls.phi(i, j, 0);
        const float Y = burning ? burning->reaction(i, j, 0) : 0.0f;
        // Only ever up: burnt material does not come back.
        p = std::max(p, static_cast<float>(shellPhi(ls.def, ls.lattice.position(Vec2i(i, j)), t, Y)));
      }
  });
}

// The same lattice points in the same order: the motion arrays (and the solver's warm start) carry over.
bool sameNodes(const TriMesh& a, const TriMesh& b) {
  return a.nodeLattice == b.nodeLattice;
}

// Rebuilds the mesh from phi. A cloth shell's positions and velocities follow the node transfer when
// the sheet burns (paper section III); after a checkpoint load (`motion` keys not those of the mesh in
// hand) they already belong to the mesh of the loaded phi, which is checked.
void remeshShell(const ShellLevelSet& ls, SolidShell& sh, ShellMotion* motion) {
  const double unit = ls.lattice.unit();
  const Vec2d origin = ls.lattice.origin;
  auto phiAt = [&](const Vec2d& p) -> double {
    const Vec2d q = (p - origin) / unit;
    return ls.phi(int(std::lround(q.x())), int(std::lround(q.y())), 0);
  };
  TriMesh next = buildTriMesh(ls.lattice, phiAt);
  bool loaded = false;
  if (motion && !motion->nodeKeys.empty()) {
    loaded = motion->nodeKeys.size() != sh.mesh.nodeCount();
    for (std::size_t i = 0; !loaded && i < sh.mesh.nodeCount(); ++i)
      loaded = motion->nodeKeys[i] != std::int64_t(latticeKey(sh.mesh.nodeLattice[i]));
  }
  NodeTransfer tr;
  transferNodalData(sh.mesh, next, float(ls.def.temperature), sh.temperature, sh.reaction, nullptr, nullptr, &tr);
  if (motion) {
    if (loaded) {
      bool match = motion->nodeKeys.size() == next.nodeCount() && motion->x.size() == 3 * next.nodeCount();
      for (std::size_t i = 0; match && i < next.nodeCount(); ++i)
        match = motion->nodeKeys[i] == std::int64_t(latticeKey(next.nodeLattice[i]));
      if (!match) throw std::runtime_error("shell mesh: the loaded nodes do not match the mesh of the loaded level set");
    } else if (!motion->x.empty() && tr.nodeCount() == next.nodeCount() && !sameNodes(sh.mesh, next)) {
      std::vector<Vec3d> material(next.nodeCount());
      for (std::size_t i = 0; i < material.size(); ++i) material[i] = shellPointInWorld(ls.def, next.nodeMaterial[i]);
      transferMotion(tr, material, motion->x, motion->v);
      motion->dv.clear();
    }
    motion->nodeKeys.resize(next.nodeCount());
    for (std::size_t i = 0; i < next.nodeCount(); ++i) motion->nodeKeys[i] = std::int64_t(latticeKey(next.nodeLattice[i]));
  }
  sh.mesh = std::move(next);
  ++sh.version;
  sh.shell = marchingTriangles(sh.mesh, sh.mesh.nodePhi);
  sh.shellWorld.resize(sh.shell.vertices.size());
  for (std::size_t v = 0; v < sh.shellWorld.size(); ++v) sh.shellWorld[v] = shellPointInWorld(ls.def, sh.shell.vertices[v]).cast<float>();
  double area = 0;
  for (const auto& t : sh.shell.triangles) {
    const Vec2f a = sh.shell.vertices[t[0]], b = sh.shell.vertices[t[1]], c = sh.shell.vertices[t[2]];
    area += 0.5 * double((b - a).x() * (c - a).y() - (b - a).y() * (c - a).x());
  }
  sh.area = area;
}

}  // namespace

void createShellEntities(World& world, const SceneDef& scene) {
  for (const ShellDef& def : scene.shells) {
    ShellLevelSet ls;
    ls.def = def;
    const Vec2d half(0.5 * def.width, 0.5 * def.height);
    ls.lattice = bcsLatticeAround(-half, half, def.latticeSpacing, def.refinementLevels);
    const int n = ls.lattice.unitsPerCell();
    ls.phi.resize(ls.lattice.cells.x() * n + 1, ls.lattice.cells.y() * n + 1, 1,
                  -std::numeric_limits<float>::infinity());
    std::optional<ShellBurning> burning;
    if (def.combustion) {
      burning.emplace();
      burning->temperature.resize(ls.phi.nx, ls.phi.ny, 1, static_cast<float>(def.temperature));
      burning->reaction.resize(ls.phi.nx, ls.phi.ny, 1, 0.0f);
      shellBurnWeights(ls, burning->weight);
    }
    fillPhi(ls, 0.0, burning ? &*burning : nullptr);
    SolidShell sh;
    remeshShell(ls, sh, nullptr);
    if (burning) copyReactionToNodes(*burning, float(def.combustion->yMax), sh);
    const Entity e = world.create(def.name);
    world.add(e, std::move(ls));
    world.add(e, std::move(sh));
    if (burning) world.add(e, std::move(*burning));
  }
}

Vec3d shellPointInWorld(const ShellDef& d, const Eigen::Vector2f& m) {
  return d.center + d.uAxis * double(m.x()) + d.vAxis * double(m.y());
}

void shellBurnWeights(const ShellLevelSet& ls, std::vector<float>& weight) {
  const Vec2d o = ls.lattice.origin;
  latticeAreaWeights(ls.phi.nx, ls.phi.ny, ls.lattice.unit(), {o.x(), o.y()}, {0.5 * ls.def.width, 0.5 * ls.def.height},
                     weight);
  // The region made non-flammable by the CSG union with `keep` neither burns nor sources fuel.
  if (!ls.def.keep) return;
  for (int j = 0; j < ls.phi.ny; ++j)
    for (int i = 0; i < ls.phi.nx; ++i) {
      const Vec2d x = ls.lattice.position(Vec2i(i, j));
      if (signedDistance(*ls.def.keep, Vec3d(x.x(), x.y(), 0)) < 0) weight[std::size_t(j) * ls.phi.nx + i] = 0.0f;
    }
}

void copyReactionToNodes(const ShellBurning& b, float yMax, SolidShell& sh) {
  const std::size_t n = sh.mesh.nodeCount();
  sh.temperature.resize(n);
  sh.reaction.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const Vec2i l = sh.mesh.nodeLattice[i];
    sh.temperature[i] = b.temperature(l.x(), l.y(), 0);
    sh.reaction[i] = std::min(b.reaction(l.x(), l.y(), 0), yMax);
  }
}

void registerShellSystems(Schedule& schedule, const SceneDef& scene, Entity fluid) {
  if (scene.shells.empty()) return;
  bool burns = false;
  for (const ShellDef& d : scene.shells) burns = burns || bool(d.combustion);
  // The mesh is a function of phi: it is rebuilt only when phi differs from the phi it was built from
  // (the sheet burnt further, or a checkpoint was loaded). A sheet that does not burn keeps its mesh.
  auto built = std::make_shared<std::vector<std::vector<float>>>(scene.shells.size());
  auto remeshChanged = [built](World& w) {
    auto& sets = w.all<ShellLevelSet>();
    const auto& owners = w.owners<ShellLevelSet>();
    for (std::size_t i = 0; i < sets.size(); ++i) {
      std::vector<float>& from = (*built)[i];
      if (from == sets[i].phi.data) continue;
      // A burning shell's nodes take their temperature and Y from the lattice in shell_burn, next.
      remeshShell(sets[i], w.require<SolidShell>(owners[i]), w.get<ShellMotion>(owners[i]));
      from = sets[i].phi.data;
    }
  };
  SystemDesc evolve;
  evolve.name = "shell_level_set";
  evolve.access.write<ShellLevelSet>().write<SolidShell>().write<ShellMotion>();
  if (burns) evolve.access.read<ShellBurning>();
  // phi from the reaction (section IX) or the procedural disc, evaluated at the end of the substep.
  // A loaded checkpoint's motion belongs to the mesh of the loaded phi, so that mesh is built before phi
  // moves on (at the first substep of a run it is the mesh in hand, and nothing changes).
  evolve.run = [remeshChanged](World& w, const StepContext& ctx) {
    remeshChanged(w);
    auto& sets = w.all<ShellLevelSet>();
    const auto& owners = w.owners<ShellLevelSet>();
    for (std::size_t i = 0; i < sets.size(); ++i) fillPhi(sets[i], ctx.time + ctx.dt, w.get<ShellBurning>(owners[i]));
  };
  schedule.add(std::move(evolve));
  SystemDesc remesh;
  remesh.name = "shell_remesh";
  remesh.access.read<ShellLevelSet>().write<SolidShell>().write<ShellMotion>();
  remesh.run = [remeshChanged](World& w, const StepContext&) { remeshChanged(w); };
  schedule.add(std::move(remesh));
  // The reaction steps on the mesh of the current phi (its lattice points' world positions come from
  // that mesh's nodes, after a checkpoint load too), so phi takes each step's Y one substep later.
  if (burns) schedule.add(makeShellBurnSystem(scene, fluid));
}

}  // namespace mb
