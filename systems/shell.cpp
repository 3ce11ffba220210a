// Thin shells in material space (paper section III): a sheet's level set on the BCS lattice points,
// a burnt-away region that only grows, and the red-green triangle mesh rebuilt from it whenever it changes.
#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>

#include "components/shell.h"
#include "components/solid_motion.h"
#include "engine/core/parallel.h"
#include "systems/solid_systems.h"

namespace mb {

namespace {

// The sheet (a rectangle centred on the material origin) minus the burnt disc of radius
// burnSpeed * (t - burnStart): phi = max(rectangle, radius - |x - burnPoint|).
double shellPhi(const ShellDef& d, const Vec2d& x, double t) {
  const Vec2d q = x.cwiseAbs() - Vec2d(0.5 * d.width, 0.5 * d.height);
  const double rect = q.cwiseMax(0.0).norm() + std::min(q.maxCoeff(), 0.0);
  const double radius = d.burnSpeed * (t - d.burnStart);
  double phi = radius <= 0 ? rect : std::max(rect, radius - (x - Vec2d(d.burnPoint.x(), d.burnPoint.y())).norm());
  // The region that does not burn stays: CSG union with the fixed shape, inside the sheet.
  if (d.keep) phi = std::min(phi, std::max(rect, signedDistance(*d.keep, Vec3d(x.x(), x.y(), 0))));
  return phi;
}

Vec3f toWorld(const ShellDef& d, const Vec2f& m) {
  return (d.center + d.uAxis * double(m.x()) + d.vAxis * double(m.y())).cast<float>();
}

void fillPhi(ShellLevelSet& ls, double t) {
  const int nx = ls.phi.nx, ny = ls.phi.ny;
  parallelBlocks(std::size_t(ny), 8, [&](std::size_t j0, std::size_t j1) {
    for (int j = int(j0); j < int(j1); ++j)
      for (int i = 0; i < nx; ++i) {
        float& p = ls.phi(i, j, 0);
        // Only ever up: burnt material does not come back.
        p = std::max(p, static_cast<float>(shellPhi(ls.def, ls.lattice.position(Vec2i(i, j)), t)));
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
      for (std::size_t i = 0; i < material.size(); ++i) material[i] = toWorld(ls.def, next.nodeMaterial[i]).cast<double>();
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
  for (std::size_t v = 0; v < sh.shellWorld.size(); ++v) sh.shellWorld[v] = toWorld(ls.def, sh.shell.vertices[v]);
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
    fillPhi(ls, 0.0);
    SolidShell sh;
    remeshShell(ls, sh, nullptr);
    const Entity e = world.create(def.name);
    world.add(e, std::move(ls));
    world.add(e, std::move(sh));
  }
}

void registerShellSystems(Schedule& schedule, const SceneDef& scene) {
  if (scene.shells.empty()) return;
  SystemDesc evolve;
  evolve.name = "shell_level_set";
  evolve.access.write<ShellLevelSet>();
  // phi set procedurally (the burning case): evaluated at the end of the substep.
  evolve.run = [](World& w, const StepContext& ctx) {
    for (ShellLevelSet& ls : w.all<ShellLevelSet>()) fillPhi(ls, ctx.time + ctx.dt);
  };
  schedule.add(std::move(evolve));
  SystemDesc remesh;
  remesh.name = "shell_remesh";
  remesh.access.read<ShellLevelSet>().write<SolidShell>().write<ShellMotion>();
  // The mesh is a function of phi: it is rebuilt only when phi differs from the phi it was built from
  // (the sheet burnt further, or a checkpoint was loaded). A sheet that does not burn keeps its mesh.
  auto built = std::make_shared<std::vector<std::vector<float>>>(scene.shells.size());
  remesh.run = [built](World& w, const StepContext&) {
    auto& sets = w.all<ShellLevelSet>();
    const auto& owners = w.owners<ShellLevelSet>();
    for (std::size_t i = 0; i < sets.size(); ++i) {
      std::vector<float>& from = (*built)[i];
      if (from == sets[i].phi.data) continue;
      remeshShell(sets[i], w.require<SolidShell>(owners[i]), w.get<ShellMotion>(owners[i]));
      from = sets[i].phi.data;
    }
  };
  schedule.add(std::move(remesh));
}

}  // namespace mb
