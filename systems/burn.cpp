// Burning shells (paper sections VII and IX). shell_burn, after the shell's remesh: each flammable point of a
// sheet's material lattice relaxes toward the temperature of the air on both sides of the sheet, ignites,
// and advances its reaction coordinate, which shell_level_set turns into phi = Y - Ymax. shell_fuel, after
// the emission: the gas the reaction released enters the fluid as a band of fuel with a divergence
// around the burning part of the sheet, and the fire already built burns it.
#include <cmath>
#include <limits>
#include <memory>

#include "components/divergence_source.h"
#include "components/fluid_domain.h"
#include "components/fuel.h"
#include "components/shell.h"
#include "components/solid_motion.h"
#include "components/temperature.h"
#include "engine/core/parallel.h"
#include "engine/fluid/burning.h"
#include "engine/grid/interpolate.h"
#include "systems/fluid_systems.h"
#include "systems/solid_systems.h"

namespace mb {

namespace {

// Where each lattice point sits on the shell's mesh: its triangle and barycentric weights, rebuilt when
// the mesh is. Points on no triangle (burnt away, or off the sheet) have tri = -1.
struct LatticeOnMesh {
  std::uint64_t version = std::numeric_limits<std::uint64_t>::max();
  std::vector<int> tri;
  std::vector<std::array<float, 2>> bary;  // weights of the triangle's first two nodes
};

void locateLattice(const ShellLevelSet& ls, const SolidShell& sh, LatticeOnMesh& out) {
  const int nx = ls.phi.nx, ny = ls.phi.ny;
  out.tri.assign(std::size_t(nx) * ny, -1);
  out.bary.assign(out.tri.size(), {0.0f, 0.0f});
  const TriMesh& m = sh.mesh;
  for (std::size_t t = 0; t < m.triCount(); ++t) {
    const Vec2i a = m.nodeLattice[m.tris[t][0]], b = m.nodeLattice[m.tris[t][1]], c = m.nodeLattice[m.tris[t][2]];
    const Vec2i lo = a.cwiseMin(b).cwiseMin(c), hi = a.cwiseMax(b).cwiseMax(c);
    // Barycentric coordinates in the integer lattice: exact for the lattice points on the triangle.
    const double det = double(b.x() - a.x()) * (c.y() - a.y()) - double(c.x() - a.x()) * (b.y() - a.y());
    if (det == 0) continue;
    for (int j = std::max(lo.y(), 0); j <= std::min(hi.y(), ny - 1); ++j)
      for (int i = std::max(lo.x(), 0); i <= std::min(hi.x(), nx - 1); ++i) {
        const std::size_t p = std::size_t(j) * nx + i;
        if (out.tri[p] >= 0) continue;
        const double wb = (double(i - a.x()) * (c.y() - a.y()) - double(c.x() - a.x()) * (j - a.y())) / det;
        const double wc = (double(b.x() - a.x()) * (j - a.y()) - double(i - a.x()) * (b.y() - a.y())) / det;
        const double wa = 1.0 - wb - wc;
        if (wa < 0 || wb < 0 || wc < 0) continue;
        out.tri[p] = int(t);
        out.bary[p] = {float(wa), float(wb)};
      }
  }
  out.version = sh.version;
}

// World positions of the shell's mesh nodes: a cloth's from its motion (State, valid after a load too),
// else the sheet's fixed plane.
void nodePositions(const ShellDef& d, const SolidShell& sh, const ShellMotion* m, std::vector<Vec3f>& x) {
  const std::size_t n = sh.mesh.nodeCount();
  x.resize(n);
  if (m && m->x.size() == 3 * n) {
    for (std::size_t i = 0; i < n; ++i) x[i] = Vec3f(float(m->x[3 * i]), float(m->x[3 * i + 1]), float(m->x[3 * i + 2]));
    return;
  }
  for (std::size_t i = 0; i < n; ++i) x[i] = shellPointInWorld(d, sh.mesh.nodeMaterial[i]).cast<float>();
}

struct BurnBuffers {
  std::vector<LatticeOnMesh> located;
  std::vector<Vec3f> nodes, normals;
  std::vector<float> air;
};

ShellReactionParams reactionParams(const ShellCombustionDef& c) {
  ShellReactionParams p;
  p.heatTransferRate = c.heatTransferRate;
  p.ignitionTemperature = c.ignitionTemperature;
  p.burnRate = c.burnRate;
  p.yMax = c.yMax;
  return p;
}

// The scene's matches: at `time` (within this substep) the points within `radius` of the material point,
// or the nearest flammable one, reach the ignition temperature.
void lightPoints(const ShellLevelSet& ls, ShellBurning& b, const StepContext& ctx) {
  const ShellCombustionDef& c = *ls.def.combustion;
  const int nx = ls.phi.nx, ny = ls.phi.ny;
  for (const auto& ig : c.ignite) {
    if (!(ig.time >= ctx.time && ig.time < ctx.time + ctx.dt)) continue;
    const Vec2d q(ig.point.x(), ig.point.y());
    std::size_t nearest = 0;
    double best = std::numeric_limits<double>::infinity();
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        const std::size_t p = std::size_t(j) * nx + i;
        if (b.weight[p] <= 0) continue;
        const double d = (ls.lattice.position(Vec2i(i, j)) - q).norm();
        if (d <= ig.radius) b.temperature.data[p] = std::max(b.temperature.data[p], float(c.ignitionTemperature));
        if (d < best) { best = d; nearest = p; }
      }
    if (std::isfinite(best))
      b.temperature.data[nearest] = std::max(b.temperature.data[nearest], float(c.ignitionTemperature));
  }
}

}  // namespace

SystemDesc makeShellBurnSystem(const SceneDef&, Entity fluid) {
  SystemDesc d;
  d.name = "shell_burn";
  d.access.read<FluidDomain>().read<Temperature>().read<ShellLevelSet>().read<ShellMotion>().write<SolidShell>()
      .write<ShellBurning>();
  auto buf = std::make_shared<BurnBuffers>();
  d.run = [buf, fluid](World& w, const StepContext& ctx) {
    const GridShape& g = w.require<FluidDomain>(fluid).shape;
    const Array3f& Tf = w.require<Temperature>(fluid).value;
    const auto& owners = w.owners<ShellBurning>();
    auto& all = w.all<ShellBurning>();
    buf->located.resize(all.size());
    for (std::size_t s = 0; s < all.size(); ++s) {
      ShellBurning& b = all[s];
      const ShellLevelSet& ls = w.require<ShellLevelSet>(owners[s]);
      SolidShell& sh = w.require<SolidShell>(owners[s]);
      if (b.weight.size() != b.reaction.size()) shellBurnWeights(ls, b.weight);  // derived; rebuilt after a load
      LatticeOnMesh& loc = buf->located[s];
      if (loc.version != sh.version) locateLattice(ls, sh, loc);
      nodePositions(ls.def, sh, w.get<ShellMotion>(owners[s]), buf->nodes);
      const TriMesh& m = sh.mesh;
      buf->normals.resize(m.triCount());
      for (std::size_t t = 0; t < m.triCount(); ++t) {
        const Vec3f& a = buf->nodes[m.tris[t][0]];
        const Vec3f n = (buf->nodes[m.tris[t][1]] - a).cross(buf->nodes[m.tris[t][2]] - a);
        buf->normals[t] = n.norm() > 0 ? Vec3f(n.normalized()) : Vec3f::Zero();
      }
      // The air on both sides of the sheet, one fluid cell off it along its normal: each face of the
      // sheet exchanges heat with its own side (the shell closes the faces between them), so the point
      // relaxes toward their mean.
      const float yMax = float(ls.def.combustion->yMax);
      buf->air.assign(b.weight.size(), std::numeric_limits<float>::quiet_NaN());
      parallelBlocks(b.weight.size(), 4096, [&](std::size_t lo, std::size_t hi) {
        for (std::size_t p = lo; p < hi; ++p) {
          const int t = loc.tri[p];
          if (t < 0 || b.weight[p] <= 0 || b.reaction.data[p] >= yMax) continue;
          const auto& tri = m.tris[std::size_t(t)];
          const float wa = loc.bary[p][0], wb = loc.bary[p][1];
          const Vec3d x = (wa * buf->nodes[tri[0]] + wb * buf->nodes[tri[1]] + (1.0f - wa - wb) * buf->nodes[tri[2]]).cast<double>();
          const Vec3d off = buf->normals[std::size_t(t)].cast<double>() * g.dx;
          buf->air[p] = 0.5f * (sampleCells(g, Tf, x + off) + sampleCells(g, Tf, x - off));
        }
      });
      lightPoints(ls, b, ctx);
      const double consumed = stepShellReaction(reactionParams(*ls.def.combustion), ctx.dt, b.weight, buf->air,
                                                b.temperature.data, b.reaction.data);
      if (b.totals.size() != 2) b.totals.assign(2, 0.0);
      b.totals[0] += consumed;
      b.gasRate = ls.def.combustion->fuelYield * consumed / ctx.dt;
      copyReactionToNodes(b, float(ls.def.combustion->yMax), sh);
    }
  };
  return d;
}

namespace {

struct FuelBuffers {
  FuelBandWorkspace band;
  std::vector<Vec3f> nodes, vertices;
  std::vector<std::array<int, 3>> burning;
};

// The embedded pieces of the sheet whose element has a node still reacting (0 < Y < Ymax); when none has
// (the burning points lie between coarse nodes), those with an ignited node.
void burningPieces(const SolidShell& sh, float yMax, std::vector<std::array<int, 3>>& out) {
  out.clear();
  for (int pass = 0; pass < 2 && out.empty(); ++pass)
    for (std::size_t t = 0; t < sh.shell.triangles.size(); ++t) {
      const auto& e = sh.mesh.tris[std::size_t(sh.shell.triangleElement[t])];
      bool burns = false;
      for (int c = 0; c < 3; ++c) {
        const float Y = sh.reaction[std::size_t(e[c])];
        burns = burns || (Y > 0 && (pass == 1 || Y < yMax));
      }
      if (burns) out.push_back(sh.shell.triangles[t]);
    }
}

}  // namespace

SystemDesc makeShellFuelSystem(const SceneDef&, Entity fluid) {
  SystemDesc d;
  d.name = "shell_fuel";
  d.access.read<FluidDomain>().read<ShellLevelSet>().read<SolidShell>().read<ShellMotion>().write<ShellBurning>()
      .write<Fuel>().write<DivergenceSource>().write<Temperature>();
  // The paper's bands (section IX): fuel 2 cells on each side of the sheet, divergence in 2.5.
  constexpr double kFuelBandCells = 2.0, kDivergenceBandCells = 2.5;
  auto buf = std::make_shared<FuelBuffers>();
  d.run = [buf, fluid](World& w, const StepContext& ctx) {
    const GridShape& g = w.require<FluidDomain>(fluid).shape;
    Fuel& fuel = w.require<Fuel>(fluid);
    Array3f& div = w.require<DivergenceSource>(fluid).value;
    Array3f& T = w.require<Temperature>(fluid).value;
    const auto& owners = w.owners<ShellBurning>();
    auto& all = w.all<ShellBurning>();
    for (std::size_t s = 0; s < all.size(); ++s) {
      ShellBurning& b = all[s];
      if (b.gasRate <= 0) continue;
      const ShellLevelSet& ls = w.require<ShellLevelSet>(owners[s]);
      const SolidShell& sh = w.require<SolidShell>(owners[s]);
      if (sh.reaction.size() != sh.mesh.nodeCount()) continue;
      burningPieces(sh, float(ls.def.combustion->yMax), buf->burning);
      // The pieces in the world: through the cloth's motion (its shellWorld is the rest shape right after
      // a remesh, until the dynamics places it), else the fixed plane.
      nodePositions(ls.def, sh, w.get<ShellMotion>(owners[s]), buf->nodes);
      buf->vertices = interpolateToShell(sh.shell, buf->nodes);
      const double deposited =
          sourceFuelBand(g, buf->vertices, buf->burning, kFuelBandCells * g.dx, kDivergenceBandCells * g.dx, b.gasRate,
                         float(ls.def.combustion->ignitionTemperature), fuel.phi, fuel.reaction, div, T, buf->band);
      b.totals[1] += deposited * ctx.dt;
    }
  };
  return d;
}

}  // namespace mb
