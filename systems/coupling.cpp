// Solids as boundaries of the fluid (paper section VIII, after Guendelman, Selle, Losasso, Fedkiw 2005):
// every substep, after the dynamics moved the solids over it, the cells inside each solid's embedded
// surface and inside the kinematic objects become Solid for the projection, and the faces next to them
// take the solid's effective velocity, its motion over that substep.
#include <algorithm>
#include <cmath>
#include <memory>

#include "components/fluid_domain.h"
#include "components/solid_boundary.h"
#include "components/solid_mesh.h"
#include "engine/core/parallel.h"
#include "engine/dynamics/kinematic.h"
#include "engine/fluid/solid_raster.h"
#include "engine/levelset/shape.h"
#include "systems/fluid_systems.h"

namespace mb {

namespace {

constexpr std::uint8_t kSolidCell = std::uint8_t(CellKind::Solid);

struct RasterBuffers {
  std::vector<LineCrossing> crossings;
  std::vector<std::uint32_t> cells;
  Array3f cellU, cellV, cellW;  ///< velocity of the covering solid at each covered cell centre
  std::vector<std::uint8_t> hasVelocity;
};

// Velocities at the covered cell centres of one solid: the nodal velocities interpolated in the element
// (world positions) that contains the centre, the embedding the paper carries every point of a solid by.
// A rigid solid's nodes carry v + omega x r, which the linear interpolation reproduces exactly.
void solidCellVelocities(const GridShape& g, const SolidMesh& sm, std::uint16_t id, const std::vector<std::uint16_t>& owner,
                         RasterBuffers& buf) {
  const TetMesh& mesh = sm.mesh;
  const double inv = 1.0 / g.dx;
  for (std::size_t t = 0; t < mesh.tetCount(); ++t) {
    const auto& tet = mesh.tets[t];
    Vec3d x[4];
    Vec3d lo = Vec3d::Constant(1e300), hi = Vec3d::Constant(-1e300);
    for (int a = 0; a < 4; ++a) {
      x[a] = sm.world[std::size_t(tet[std::size_t(a)])].cast<double>();
      lo = lo.cwiseMin(x[a]);
      hi = hi.cwiseMax(x[a]);
    }
    int i0[3], i1[3];
    const int n[3] = {g.nx, g.ny, g.nz};
    bool empty = false;
    for (int d = 0; d < 3; ++d) {
      i0[d] = std::max(0, int(std::ceil((lo[d] - g.origin[d]) * inv - 0.5)));
      i1[d] = std::min(n[d] - 1, int(std::floor((hi[d] - g.origin[d]) * inv - 0.5)));
      empty = empty || i0[d] > i1[d];
    }
    if (empty) continue;
    for (int k = i0[2]; k <= i1[2]; ++k)
      for (int j = i0[1]; j <= i1[1]; ++j)
        for (int i = i0[0]; i <= i1[0]; ++i) {
          const std::size_t c = std::size_t(i) + std::size_t(g.nx) * (std::size_t(j) + std::size_t(g.ny) * std::size_t(k));
          if (owner[c] != id || buf.hasVelocity[c]) continue;
          std::array<double, 4> w;
          if (!tetBarycentric(x[0], x[1], x[2], x[3], g.cellCenter(i, j, k), w)) continue;
          if (*std::min_element(w.begin(), w.end()) < -1e-9) continue;
          Vec3d v = Vec3d::Zero();
          for (int a = 0; a < 4; ++a) v += w[std::size_t(a)] * sm.velocity[std::size_t(tet[std::size_t(a)])].cast<double>();
          buf.cellU.data[c] = float(v.x());
          buf.cellV.data[c] = float(v.y());
          buf.cellW.data[c] = float(v.z());
          buf.hasVelocity[c] = 1;
        }
  }
}

// Faces of one axis: the mean of the velocities of the covered cells on either side (0 where neither is
// covered by a moving solid; static obstacles and walls are 0 too).
void faceVelocities(const GridShape& g, int axis, const std::vector<std::uint16_t>& owner, const Array3f& cellVel,
                    Array3f& face) {
  const int nx = face.nx, ny = face.ny, nz = face.nz;
  const std::size_t sx = 1, sy = std::size_t(g.nx), sz = std::size_t(g.nx) * std::size_t(g.ny);
  const std::size_t stride = axis == 0 ? sx : axis == 1 ? sy : sz;
  const int n[3] = {g.nx, g.ny, g.nz};
  parallelBlocks(std::size_t(ny) * nz, 64, [&](std::size_t r0, std::size_t r1) {
    for (std::size_t r = r0; r < r1; ++r) {
      const int j = int(r % std::size_t(ny)), k = int(r / std::size_t(ny));
      for (int i = 0; i < nx; ++i) {
        const int idx[3] = {i, j, k};
        const int ia = idx[axis];
        float sum = 0.0f;
        int count = 0;
        const std::size_t cHigh = std::size_t(i) * sx + std::size_t(j) * sy + std::size_t(k) * sz;
        if (ia < n[axis] && owner[cHigh]) { sum += cellVel.data[cHigh]; ++count; }
        if (ia > 0 && owner[cHigh - stride]) { sum += cellVel.data[cHigh - stride]; ++count; }
        face.data[std::size_t(i) + std::size_t(nx) * r] = count ? sum / float(count) : 0.0f;
      }
    }
  });
}

}  // namespace

SystemDesc makeRasterizeSolidsSystem(const SceneDef& scene, Entity fluid) {
  SystemDesc d;
  d.name = "rasterize_solids";
  d.access.read<FluidDomain>().read<SolidMesh>().write<SolidBoundary>();
  std::vector<KinematicObject> objects;
  for (const KinematicDef& k : scene.kinematics) {
    KinematicObject o;
    o.shape = k.shape;
    o.friction = k.friction;
    for (const auto& [t, off] : k.path) o.path.push_back({t, off});
    objects.push_back(std::move(o));
  }
  auto buf = std::make_shared<RasterBuffers>();
  d.run = [=](World& w, const StepContext& ctx) {
    const FluidDomain& dom = w.require<FluidDomain>(fluid);
    const GridShape& g = dom.shape;
    SolidBoundary& sb = w.require<SolidBoundary>(fluid);
    const std::size_t cells = g.cellCount();
    sb.cellKind = dom.cellKind;
    sb.owner.assign(cells, 0);
    RasterBuffers& b = *buf;
    for (Array3f* a : {&b.cellU, &b.cellV, &b.cellW})
      if (a->size() != cells) a->resize(g.nx, g.ny, g.nz);
    b.hasVelocity.assign(cells, 0);
    std::uint16_t id = 0;
    // Solids (deformable, rigid, or standing where their shape puts them), from the embedded surface
    // where the dynamics left it: the end of this substep.
    const std::vector<Entity>& solids = w.owners<SolidMesh>();
    for (const Entity e : solids) {
      const SolidMesh& sm = w.require<SolidMesh>(e);
      ++id;
      if (sm.surface.triangles.empty()) continue;
      b.cells.clear();
      insideCells(g, sm.surfaceWorld, sm.surface.triangles, b.cells, b.crossings);
      for (const std::uint32_t c : b.cells) {
        sb.cellKind.data[c] = kSolidCell;
        sb.owner[c] = id;
      }
      if (!sm.velocity.empty()) solidCellVelocities(g, sm, id, sb.owner, b);
      // A covered centre in no element (the surface within rounding of the mesh's own boundary) takes the
      // mean nodal velocity.
      Vec3d mean = Vec3d::Zero();
      for (const Vec3f& v : sm.velocity) mean += v.cast<double>();
      if (!sm.velocity.empty()) mean /= double(sm.velocity.size());
      for (const std::uint32_t c : b.cells)
        if (!b.hasVelocity[c]) {
          b.cellU.data[c] = float(mean.x());
          b.cellV.data[c] = float(mean.y());
          b.cellW.data[c] = float(mean.z());
          b.hasVelocity[c] = 1;
        }
    }
    // Kinematic objects where their path puts them at the end of the substep, moving at the path's mean
    // velocity over it (the effective velocity).
    const double t1 = ctx.time + ctx.dt;
    for (const KinematicObject& o : objects) {
      ++id;
      const ShapeDef s = kinematicShapeAt(o, t1);
      const Vec3d vel = ctx.dt > 0 ? Vec3d((kinematicOffset(o, t1) - kinematicOffset(o, ctx.time)) / ctx.dt) : Vec3d::Zero();
      Vec3d lo, hi;
      shapeBounds(s, lo, hi);
      int l[3], h[3];
      const int n[3] = {g.nx, g.ny, g.nz};
      for (int a = 0; a < 3; ++a) {
        l[a] = std::isfinite(lo[a]) ? std::max(0, int(std::floor((lo[a] - g.origin[a]) / g.dx - 0.5))) : 0;
        h[a] = std::isfinite(hi[a]) ? std::min(n[a] - 1, int(std::ceil((hi[a] - g.origin[a]) / g.dx - 0.5))) : n[a] - 1;
      }
      if (l[0] > h[0] || l[1] > h[1] || l[2] > h[2]) continue;
      const int rows = (h[1] - l[1] + 1) * (h[2] - l[2] + 1);
      parallelBlocks(std::size_t(rows), 16, [&](std::size_t r0, std::size_t r1) {
        for (std::size_t r = r0; r < r1; ++r) {
          const int j = l[1] + int(r % std::size_t(h[1] - l[1] + 1)), k = l[2] + int(r / std::size_t(h[1] - l[1] + 1));
          for (int i = l[0]; i <= h[0]; ++i) {
            if (signedDistance(s, g.cellCenter(i, j, k)) >= 0.0) continue;
            const std::size_t c = std::size_t(i) + std::size_t(g.nx) * (std::size_t(j) + std::size_t(g.ny) * std::size_t(k));
            if (sb.owner[c]) continue;  // a solid already covers it
            sb.cellKind.data[c] = kSolidCell;
            sb.owner[c] = id;
            b.cellU.data[c] = float(vel.x());
            b.cellV.data[c] = float(vel.y());
            b.cellW.data[c] = float(vel.z());
          }
        }
      });
    }
    std::size_t covered = 0;
    for (std::size_t c = 0; c < cells; ++c) covered += sb.owner[c] != 0;
    sb.solidCells = covered;
    if (sb.u.size() != std::size_t(g.nx + 1) * g.ny * g.nz) {
      sb.u.resize(g.nx + 1, g.ny, g.nz);
      sb.v.resize(g.nx, g.ny + 1, g.nz);
      sb.w.resize(g.nx, g.ny, g.nz + 1);
    }
    faceVelocities(g, 0, sb.owner, b.cellU, sb.u);
    faceVelocities(g, 1, sb.owner, b.cellV, sb.v);
    faceVelocities(g, 2, sb.owner, b.cellW, sb.w);
  };
  return d;
}

}  // namespace mb
