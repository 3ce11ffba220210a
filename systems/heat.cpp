// Heat of the solids (issue 12; paper section IX: the melting speed is a function of temperature): the
// nodes near a solid's surface take heat from the fluid around it, the rest follow by conduction through
// the mesh, and the procedural hot band holds its nodes at its temperature.
#include <cmath>
#include <memory>

#include "components/fluid_domain.h"
#include "components/material_level_set.h"
#include "components/solid_mesh.h"
#include "components/solid_motion.h"
#include "components/temperature.h"
#include "engine/grid/interpolate.h"
#include "engine/mesh/tet_heat.h"
#include "engine/mesh/tet_locator.h"
#include "systems/solid_systems.h"

namespace mb {

namespace {

struct HeatBuffers {
  std::vector<TetHeat> heat;
  std::vector<TetLocator> locator;
  std::vector<std::uint64_t> version;  // SolidMesh::version + 1 the buffers were built for (0: none)
  std::vector<float> rate, ambient;
};

}  // namespace

Vec3d materialPointOneCellOut(const MaterialGrid& phi, const Vec3i& l, const Vec3d& X, double phiX, double dx) {
  // The outward unit normal at lattice point l, by central differences.
  Vec3d n;
  for (int d = 0; d < 3; ++d) {
    Vec3i a = l, b = l;
    a[d] -= 1;
    b[d] += 1;
    n[d] = phi.atClamped(b) - phi.atClamped(a);
  }
  const double len = n.norm();
  if (len > 0) n /= len;
  else n.setZero();
  return X + n * (dx - phiX);
}

SystemDesc makeSolidHeatSystem(const SceneDef& scene, Entity fluid,
                               std::function<void(const MaterialLevelSet&, SolidMesh&, std::size_t)> meshAfterLoad) {
  SystemDesc d;
  d.name = "solid_heat";
  d.access.read<FluidDomain>().read<Temperature>().read<MaterialLevelSet>().read<SolidMotion>().write<SolidMesh>();
  auto b = std::make_shared<HeatBuffers>();
  const std::size_t count = scene.solids.size();
  b->heat.resize(count);
  b->locator.resize(count);
  b->version.assign(count, 0);
  d.run = [b, fluid, meshAfterLoad](World& w, const StepContext& ctx) {
    const GridShape& g = w.require<FluidDomain>(fluid).shape;
    const Array3f& Tf = w.require<Temperature>(fluid).value;
    auto& sets = w.all<MaterialLevelSet>();
    const auto& owners = w.owners<MaterialLevelSet>();
    for (std::size_t s = 0; s < sets.size(); ++s) {
      const MaterialLevelSet& ls = sets[s];
      const SolidDef& def = ls.def;
      if (!def.exchangesHeat()) continue;
      SolidMesh& sm = w.require<SolidMesh>(owners[s]);
      meshAfterLoad(ls, sm, s);
      if (sm.mesh.nodeCount() == 0 || sm.temperature.size() != sm.mesh.nodeCount()) continue;
      if (b->version[s] != sm.version + 1) {
        assembleTetHeat(sm.mesh, b->heat[s]);
        b->locator[s].build(sm.mesh, ls.lattice.unitsPerCell());
        b->version[s] = sm.version + 1;
      }
      const std::size_t n = sm.mesh.nodeCount();
      b->rate.assign(n, 0.0f);
      b->ambient.assign(n, 0.0f);
      if (def.heatTransferRate > 0) {
        // Nodes within one fluid cell of the surface (or outside it) read the fluid one cell outside the
        // surface, along the level set's normal, where the cell is fluid and not the solid's own.
        const SolidMotion* motion = w.get<SolidMotion>(owners[s]);
        for (std::size_t i = 0; i < n; ++i) {
          // From the level set, not mesh.nodePhi: after a load the mesh is rebuilt only when its nodes
          // changed, so its nodePhi can be the values it was built with, not the loaded ones.
          const double phi = ls.phi.atClamped(sm.mesh.nodeLattice[i]);
          if (phi < -g.dx) continue;
          const Vec3d X = materialPointOneCellOut(ls.phi, sm.mesh.nodeLattice[i], sm.mesh.nodeMaterial[i].cast<double>(), phi, g.dx);
          Vec3d x, v;
          embeddedPointInWorld(sm, motion, b->locator[s], ls.lattice, X, x, v);
          b->rate[i] = static_cast<float>(def.heatTransferRate);
          b->ambient[i] = sampleCells(g, Tf, x);
        }
      }
      stepTetHeat(sm.mesh, b->heat[s], def.thermalDiffusivity, b->rate, b->ambient, ctx.dt, sm.temperature);
      // The hot band holds the nodes that are below its height in the world (a body that falls onto a hot
      // plate heats where it lands, Fig. 10).
      if (std::isfinite(def.hotBandHeight)) {
        const SolidMotion* motion = w.get<SolidMotion>(owners[s]);
        for (std::size_t i = 0; i < n; ++i)
          if (solidNodeWorld(sm, motion, i).y() < def.hotBandHeight) sm.temperature[i] = static_cast<float>(def.hotBandTemperature);
      }
    }
  };
  return d;
}

}  // namespace mb
