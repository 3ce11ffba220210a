// Solids and fluids together (paper section VIII, after Guendelman, Selle, Losasso, Fedkiw 2005).
// rasterize_solids: every substep, after the dynamics moved the solids over it, the cells inside each
// solid's embedded surface and inside the kinematic objects become Solid for the projection, the faces
// next to them take the solid's effective velocity (its motion over that substep), and the faces a shell
// crosses are closed. coupling_pressure (two-way): the variable-density coupling solve at the start of
// the substep and the forces it puts on the moving solids and cloth, which the dynamics then apply
// (rigid bodies solved rigid and cloth nodes with their velocities eliminated into the solve,
// engine/fluid/coupling.h).
#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>

#include "components/coupling_forces.h"
#include "components/divergence_source.h"
#include "components/fluid_domain.h"
#include "components/liquid.h"
#include "components/mac_velocity.h"
#include "components/material_level_set.h"
#include "components/shell.h"
#include "components/solid_boundary.h"
#include "components/solid_mesh.h"
#include "components/solid_motion.h"
#include "components/solver_stats.h"
#include "engine/core/parallel.h"
#include "engine/dynamics/kinematic.h"
#include "engine/dynamics/cloth.h"
#include "engine/dynamics/rigid.h"
#include "engine/levelset/extrapolate.h"
#include "engine/fluid/coupling.h"
#include "engine/fluid/solid_raster.h"
#include "engine/levelset/shape.h"
#include "systems/fluid_systems.h"
#include "systems/solid_systems.h"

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
void solidCellVelocities(const GridShape& g, const SolidMesh& sm, const std::vector<Vec3d>& nodeVelocity, std::uint16_t id,
                         const std::vector<std::uint16_t>& owner, RasterBuffers& buf) {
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
          for (int a = 0; a < 4; ++a) v += w[std::size_t(a)] * nodeVelocity[std::size_t(tet[std::size_t(a)])];
          buf.cellU.data[c] = float(v.x());
          buf.cellV.data[c] = float(v.y());
          buf.cellW.data[c] = float(v.z());
          buf.hasVelocity[c] = 1;
        }
  }
}

// The cell rows on the two sides of face row (j, k) of `axis` (a face row's cells along x all lie in the
// rows (j, k) and, along y or z, the row below): whether any of their cells passes `test`. Most face rows of
// a large grid have no solid on either side; the per-face loops skip those.
template <class T, class Test>
bool faceRowTouches(const GridShape& g, int axis, int j, int k, const T* cells, const Test& test) {
  const std::size_t nx = std::size_t(g.nx);
  auto rowHas = [&](int jj, int kk) {
    const T* row = cells + nx * (std::size_t(jj) + std::size_t(g.ny) * std::size_t(kk));
    bool any = false;
    for (std::size_t i = 0; i < nx; ++i) any |= test(row[i]);
    return any;
  };
  const int n = axis == 1 ? g.ny : g.nz, a = axis == 1 ? j : k;  // along the axis (y or z)
  if (axis == 0) return rowHas(j, k);
  const bool high = a < n && rowHas(j, k);
  if (high) return true;
  return a > 0 && (axis == 1 ? rowHas(j - 1, k) : rowHas(j, k - 1));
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
      if (!faceRowTouches(g, axis, j, k, owner.data(), [](std::uint16_t o) { return o != 0; })) {
        std::fill_n(face.data.begin() + std::ptrdiff_t(std::size_t(nx) * r), nx, 0.0f);
        continue;
      }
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


// The solids and kinematic objects on the grid: the solids where their meshes are now, the objects where
// their paths put them at `shapeTime`, moving at their mean velocity over [t0, t1]. With `predict`, a
// solid's nodal velocities v + (t1 - t0) a, a its last step's acceleration from all but the fluid
// (CouplingForces::nodeAccel; gravity before a first step): the coupling solve's u_old. `density[id]` receives each owner's density when it is a moving body
// (deformable or rigid), 0 for what does not move with the fluid's forces.
}  // namespace

std::size_t closeShellFaces(World& w, const GridShape& g, FaceWeights& faces, Array3f* u, Array3f* v, Array3f* wv) {
  const std::vector<Entity>& shells = w.owners<SolidShell>();
  if (shells.empty()) return 0;
  const std::size_t dims[3][3] = {{std::size_t(g.nx) + 1, std::size_t(g.ny), std::size_t(g.nz)},
                                  {std::size_t(g.nx), std::size_t(g.ny) + 1, std::size_t(g.nz)},
                                  {std::size_t(g.nx), std::size_t(g.ny), std::size_t(g.nz) + 1}};
  Array3f* weight[3] = {&faces.x, &faces.y, &faces.z};
  Array3f* vel[3] = {u, v, wv};
  for (int a = 0; a < 3; ++a) {
    if (weight[a]->size() != dims[a][0] * dims[a][1] * dims[a][2])
      weight[a]->resize(int(dims[a][0]), int(dims[a][1]), int(dims[a][2]));
    std::fill(weight[a]->data.begin(), weight[a]->data.end(), 1.0f);
  }
  std::vector<LineCrossing> crossings;
  std::vector<FaceHit> hits;
  std::vector<Vec3f> nodes, positions, velocity;
  std::size_t closed = 0;
  for (const Entity e : shells) {
    const SolidShell& sh = w.require<SolidShell>(e);
    if (sh.shell.triangles.empty()) continue;
    // Cloth: where its motion (State) puts it now, so the faces are the same after a resume; a sheet that
    // does not move: its mapped mesh.
    const ShellMotion* m = w.get<ShellMotion>(e);
    const bool moving = m && m->x.size() == 3 * sh.mesh.nodeCount() && m->v.size() == m->x.size();
    if (moving) {
      nodes.resize(sh.mesh.nodeCount());
      for (std::size_t i = 0; i < nodes.size(); ++i) nodes[i] = Vec3f(float(m->x[3 * i]), float(m->x[3 * i + 1]), float(m->x[3 * i + 2]));
      positions = interpolateToShell(sh.shell, nodes);
      for (std::size_t i = 0; i < nodes.size(); ++i) nodes[i] = Vec3f(float(m->v[3 * i]), float(m->v[3 * i + 1]), float(m->v[3 * i + 2]));
      velocity = interpolateToShell(sh.shell, nodes);
    } else {
      if (sh.shellWorld.size() != sh.shell.vertices.size()) continue;
      positions = sh.shellWorld;
    }
    for (int a = 0; a < 3; ++a) {
      crossedFaces(g, a, positions, sh.shell.triangles, hits, crossings);
      for (const FaceHit& h : hits) {
        weight[a]->data[h.face] = 0.0f;
        if (!vel[a]) continue;
        float s = 0.0f;
        if (moving) {
          const auto& t = sh.shell.triangles[h.triangle];
          for (int k = 0; k < 3; ++k) s += h.bary[std::size_t(k)] * velocity[std::size_t(t[std::size_t(k)])][a];
        }
        vel[a]->data[h.face] = s;
      }
      closed += hits.size();
    }
  }
  return closed;
}

namespace {

struct VelocityPrediction {
  bool enabled = false;
  Vec3d gravity = Vec3d::Zero();
};

void rasterize(World& w, const FluidDomain& dom, const std::vector<KinematicObject>& objects, double shapeTime, double t0,
               double t1, const VelocityPrediction& predict, RasterBuffers& b, SolidBoundary& sb,
               std::vector<double>* density) {
  const GridShape& g = dom.shape;
  const std::size_t cells = g.cellCount();
  sb.cellKind = dom.cellKind;
  sb.owner.assign(cells, 0);
  for (Array3f* a : {&b.cellU, &b.cellV, &b.cellW})
    if (a->size() != cells) a->resize(g.nx, g.ny, g.nz);
  b.hasVelocity.assign(cells, 0);
  if (density) density->assign(1, 0.0);
  std::uint16_t id = 0;
  std::vector<Vec3d> nodeVelocity;
  // Solids (deformable, rigid, or standing where their shape puts them), from the embedded surface.
  const std::vector<Entity>& solids = w.owners<SolidMesh>();
  for (const Entity e : solids) {
    const SolidMesh& sm = w.require<SolidMesh>(e);
    ++id;
    if (density) {
      const SolidDynamicsDef& d = w.require<MaterialLevelSet>(e).def.dynamics;
      density->push_back(d.kind == SolidMotionKind::Kinematic ? 0.0 : d.density);
    }
    if (sm.surface.triangles.empty()) continue;
    b.cells.clear();
    insideCells(g, sm.surfaceWorld, sm.surface.triangles, b.cells, b.crossings);
    for (const std::uint32_t c : b.cells) {
      sb.cellKind.data[c] = kSolidCell;
      sb.owner[c] = id;
    }
    Vec3d mean = Vec3d::Zero();
    if (!sm.velocity.empty()) {
      nodeVelocity.resize(sm.velocity.size());
      const CouplingForces* cf = predict.enabled ? w.get<CouplingForces>(e) : nullptr;
      const bool accel = cf && cf->nodeAccel.size() == 3 * nodeVelocity.size();
      const double h = t1 - t0;
      for (std::size_t i = 0; i < nodeVelocity.size(); ++i) {
        nodeVelocity[i] = sm.velocity[i].cast<double>();
        if (accel) nodeVelocity[i] += h * Vec3d(cf->nodeAccel[3 * i], cf->nodeAccel[3 * i + 1], cf->nodeAccel[3 * i + 2]);
        else if (predict.enabled) nodeVelocity[i] += h * predict.gravity;
        mean += nodeVelocity[i];
      }
      mean /= double(nodeVelocity.size());
      solidCellVelocities(g, sm, nodeVelocity, id, sb.owner, b);
    }
    // A covered centre in no element (the surface within rounding of the mesh's own boundary) takes the
    // mean nodal velocity.
    for (const std::uint32_t c : b.cells)
      if (!b.hasVelocity[c]) {
        b.cellU.data[c] = float(mean.x());
        b.cellV.data[c] = float(mean.y());
        b.cellW.data[c] = float(mean.z());
        b.hasVelocity[c] = 1;
      }
  }
  // Kinematic objects, moving at the path's mean velocity over the substep (the effective velocity).
  for (const KinematicObject& o : objects) {
    ++id;
    if (density) density->push_back(0.0);
    const ShapeDef s = kinematicShapeAt(o, shapeTime);
    const Vec3d vel = t1 > t0 ? Vec3d((kinematicOffset(o, t1) - kinematicOffset(o, t0)) / (t1 - t0)) : Vec3d::Zero();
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
  // Thin shells (paper section VIII: [4] couples cloth through the faces it crosses).
  sb.closedFaces = closeShellFaces(w, g, sb.faces, &sb.u, &sb.v, &sb.w);
}

}  // namespace

namespace {

// Buffers of the coupling solve, allocated once and reused.
struct CouplingBuffers {
  RasterBuffers raster;
  SolidBoundary solids;         // the solids at the start of the substep, with u_old in them
  std::vector<double> density;  // per owner id; 0: not a moving body
  Array3u8 kind;
  FaceWeights weights;
  Array3f u, v, w, phi, pressure;
  CouplingWorkspace solve;
  PressureSampler sampler;
  std::vector<Vec3d> vertexForce;
  // Rigid bodies solved rigid: per owner id whether it is one and its body (-1: none, melted away), the
  // densities couplingFaces sees (theirs 0), the bodies and their terms, and each solid's signed distance,
  // mass properties (material frame) and area, rebuilt when its mesh changes.
  std::vector<std::uint8_t> rigidOwner;
  std::vector<int> rigidBodyOf;
  std::vector<double> faceDensity;
  std::vector<RigidCouplingBody> rigidBodies;
  std::vector<LowRankTerm> rigidTerms;
  struct RigidShape {
    std::uint64_t version = ~std::uint64_t(0);
    std::shared_ptr<RigidSdf> sdf;
    MassProperties mass;
    double area = 0.0;
  };
  std::vector<RigidShape> shapes;  // per solid, in owners<SolidMesh>() order
  CellExtensionWorkspace extension;
  // Moving sheets (cloth) in the solve: per shell its cloth body (masses, pins; rebuilt when its mesh
  // changes), the terms of all sheets' nodes with their nodes, and each sheet's range of terms.
  struct Cloth {
    std::uint64_t version = ~std::uint64_t(0);
    ClothBody body;
  };
  std::vector<Cloth> cloth;  // per shell, in owners<ShellMotion>() order
  std::vector<ShellFaceHit> shellHits;
  std::vector<FaceHit> faceHits;
  std::vector<LineCrossing> crossings;
  std::vector<LowRankTerm> shellTerms, solveTerms;
  std::vector<std::uint32_t> shellTermNode;
  std::vector<std::pair<Entity, std::array<std::size_t, 2>>> shellRanges;
};

double surfaceArea(const std::vector<Vec3f>& x, const std::vector<std::array<int, 3>>& triangles) {
  double a = 0.0;
  for (const auto& t : triangles) {
    const Vec3d p0 = x[std::size_t(t[0])].cast<double>();
    a += 0.5 * (x[std::size_t(t[1])].cast<double>() - p0).cross(x[std::size_t(t[2])].cast<double>() - p0).norm();
  }
  return a;
}

// The rigid motion (v at `centre`, omega) that fits nodal velocities best in least squares: exact for
// the velocities of a rigid body, which the predicted ones are.
void fitRigidVelocity(const std::vector<Vec3f>& x, const std::vector<Vec3d>& v, const Vec3d& centre, Vec3d& V, Vec3d& omega) {
  Eigen::Matrix<double, 6, 6> N = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> rhs = Eigen::Matrix<double, 6, 1>::Zero();
  for (std::size_t i = 0; i < x.size(); ++i) {
    const Vec3d r = x[i].cast<double>() - centre;
    Eigen::Matrix<double, 3, 6> A;
    A.leftCols<3>().setIdentity();
    A.rightCols<3>() << 0, r.z(), -r.y(), -r.z(), 0, r.x(), r.y(), -r.x(), 0;  // omega x r = -[r]x omega
    N += A.transpose() * A;
    rhs += A.transpose() * v[i];
  }
  const Eigen::Matrix<double, 6, 1> U = N.ldlt().solve(rhs);
  V = U.head<3>();
  omega = U.tail<3>();
}

// Faces of one axis: u_old (u* of the fluid, or the solid's where a side is covered or a static
// boundary) and the weight rho_ref / rho_face (rho_solid where a side is a moving body).
void couplingFaces(const GridShape& g, int axis, const Array3u8& kind, const std::vector<std::uint16_t>& owner,
                   const std::vector<double>& density, double rhoRef, const Array3f& ustar, const Array3f& usolid,
                   Array3f& uold, Array3f& weight) {
  const int fx = ustar.nx, fy = ustar.ny, fz = ustar.nz;
  if (uold.size() != ustar.size()) uold.resize(fx, fy, fz);
  if (weight.size() != ustar.size()) weight.resize(fx, fy, fz);
  const std::size_t stride = axis == 0 ? 1 : axis == 1 ? std::size_t(g.nx) : std::size_t(g.nx) * std::size_t(g.ny);
  const int n[3] = {g.nx, g.ny, g.nz};
  parallelBlocks(std::size_t(fy) * fz, 64, [&](std::size_t r0, std::size_t r1) {
    for (std::size_t r = r0; r < r1; ++r) {
      const int j = int(r % std::size_t(fy)), k = int(r / std::size_t(fy));
      // No body and no Solid cell beside the row: u* and weight 1 throughout.
      if (!faceRowTouches(g, axis, j, k, owner.data(), [](std::uint16_t o) { return o != 0; }) &&
          !faceRowTouches(g, axis, j, k, kind.ptr(), [](std::uint8_t c) { return c == std::uint8_t(CellKind::Solid); })) {
        const std::size_t f0 = std::size_t(fx) * r;
        std::copy_n(ustar.data.begin() + std::ptrdiff_t(f0), fx, uold.data.begin() + std::ptrdiff_t(f0));
        std::fill_n(weight.data.begin() + std::ptrdiff_t(f0), fx, 1.0f);
        continue;
      }
      for (int i = 0; i < fx; ++i) {
        const int idx[3] = {i, j, k};
        const std::size_t f = std::size_t(i) + std::size_t(fx) * r;
        const std::size_t hi = std::size_t(i) + std::size_t(g.nx) * (std::size_t(j) + std::size_t(g.ny) * std::size_t(k));
        bool boundary = false;
        double rho = 0.0;  // the heaviest moving body on either side
        for (int side = 0; side < 2; ++side) {
          const int ia = idx[axis] - side;
          if (ia < 0 || ia >= n[axis]) continue;
          const std::size_t c = side ? hi - stride : hi;
          const std::uint16_t o = owner[c];
          if (o && density[o] > 0) rho = std::max(rho, density[o]);
          else if (kind.data[c] == std::uint8_t(CellKind::Solid)) boundary = true;
        }
        const bool solid = rho > 0 || boundary;
        uold.data[f] = solid ? usolid.data[f] : ustar.data[f];
        weight.data[f] = rho > 0 ? float(rhoRef / rho) : 1.0f;
      }
    }
  });
}

}  // namespace

SystemDesc makeCouplingPressureSystem(const SceneDef& scene, Entity fluid) {
  SystemDesc d;
  d.name = "coupling_pressure";
  d.access.read<FluidDomain>().read<MacVelocity>().read<SolidMotion>().read<MaterialLevelSet>().read<DivergenceSource>();
  d.access.write<SolidMesh>().read<SolidShell>().read<ShellMotion>().read<ShellLevelSet>();
  d.access.write<CouplingForces>().write<SolverStats>();
  const bool liquid = scene.liquid.has_value();
  if (liquid) d.access.read<LiquidLevelSet>();
  const std::vector<KinematicObject> objects = kinematicObjects(scene);
  MgpcgOptions opt;
  opt.tolerance = scene.fluid.pressureTolerance;
  opt.maxIterations = scene.fluid.pressureMaxIterations;
  const bool failUnconverged = scene.fluid.pressureUnconverged == UnconvergedPolicy::Error;
  auto buf = std::make_shared<CouplingBuffers>();
  VelocityPrediction predict;
  predict.enabled = scene.couplingPredictVelocity;
  predict.gravity = scene.fluid.gravity;
  const bool rigidVariational = scene.couplingRigidVariational;
  d.run = [=](World& w, const StepContext& ctx) {
    CouplingBuffers& b = *buf;
    const FluidDomain& dom = w.require<FluidDomain>(fluid);
    const GridShape& g = dom.shape;
    const std::size_t cells = g.cellCount();
    // The solids where they are at the start of the substep (from their State: after a resume the meshes
    // stand where they were built), moving at their velocity predicted over it without the fluid's
    // pressure (u_old in the solid, paper section VIII).
    for (const Entity e : w.owners<CouplingForces>())
      if (w.get<SolidMesh>(e)) placeSolidFromMotion(w, e);
    rasterize(w, dom, objects, ctx.time, ctx.time, ctx.time + ctx.dt, predict, b.raster, b.solids, &b.density);
    const Array3f* phi = liquid ? &w.require<LiquidLevelSet>(fluid).phi : nullptr;
    b.kind = b.solids.cellKind;
    if (phi) b.phi = *phi;
    // Rigid bodies solved rigid keep the fluid's cells (addRigidCouplingBodies shares the faces).
    const std::vector<Entity>& solids = w.owners<SolidMesh>();
    b.rigidOwner.assign(b.density.size(), 0);
    b.faceDensity = b.density;
    if (rigidVariational)
      for (std::size_t o = 1; o <= solids.size() && o < b.density.size(); ++o)
        if (b.density[o] > 0 && w.require<MaterialLevelSet>(solids[o - 1]).def.dynamics.kind == SolidMotionKind::Rigid) {
          b.rigidOwner[o] = 1;
          b.faceDensity[o] = 0.0;
        }
    // In a rigid body's cells the solve reads the liquid's level set where the faces are shared with it:
    // there it must continue the free surface straight through the body (the linear extension), not hold
    // the nearest liquid's value (the constant extension liquid_in_solids leaves in moving solids for the
    // advection), which puts air and liquid side by side inside the body and so horizontal pressure
    // differences across faces the body mostly covers: a melting ice cube took a torque about the vertical
    // from them and tumbled.
    if (phi && std::find(b.rigidOwner.begin(), b.rigidOwner.end(), std::uint8_t(1)) != b.rigidOwner.end())
      extendIntoCells(g, b.solids.cellKind, std::uint8_t(CellKind::Solid), float(4 * g.dx), b.phi, b.extension);
    for (std::size_t c = 0; c < cells; ++c) {
      const std::uint16_t o = b.solids.owner[c];
      if (o && b.rigidOwner[o]) {
        if (dom.cellKind.data[c] == std::uint8_t(CellKind::Solid)) b.kind.data[c] = std::uint8_t(CellKind::Solid);
        else b.kind.data[c] = std::uint8_t(!phi || b.phi.data[c] < 0 ? CellKind::Fluid : CellKind::Air);
      } else if (o && b.density[o] > 0) {
        b.kind.data[c] = std::uint8_t(CellKind::Fluid);  // a moving body's cells are unknowns
        if (phi) b.phi.data[c] = 0.0f;                   // their faces to air are Dirichlet at the air centre
      } else if (phi && b.kind.data[c] != std::uint8_t(CellKind::Solid)) {
        b.kind.data[c] = std::uint8_t(phi->data[c] < 0 ? CellKind::Fluid : CellKind::Air);
      }
    }
    const double rhoRef = dom.gasDensity;
    const MacVelocity& vel = w.require<MacVelocity>(fluid);
    couplingFaces(g, 0, b.kind, b.solids.owner, b.faceDensity, rhoRef, vel.u, b.solids.u, b.u, b.weights.x);
    couplingFaces(g, 1, b.kind, b.solids.owner, b.faceDensity, rhoRef, vel.v, b.solids.v, b.v, b.weights.y);
    couplingFaces(g, 2, b.kind, b.solids.owner, b.faceDensity, rhoRef, vel.w, b.solids.w, b.w, b.weights.z);
    if (b.solids.closedFaces) {
      // The shells' closed faces stay closed in the coupling solve, at the shell's velocity.
      const Array3f* closed[3] = {&b.solids.faces.x, &b.solids.faces.y, &b.solids.faces.z};
      Array3f* wts[3] = {&b.weights.x, &b.weights.y, &b.weights.z};
      Array3f* uo[3] = {&b.u, &b.v, &b.w};
      const Array3f* us[3] = {&b.solids.u, &b.solids.v, &b.solids.w};
      for (int a = 0; a < 3; ++a)
        parallelBlocks(closed[a]->size(), std::size_t(1) << 15, [&](std::size_t b0, std::size_t b1) {
          for (std::size_t f = b0; f < b1; ++f)
            if (closed[a]->data[f] == 0.0f) {
              wts[a]->data[f] = 0.0f;
              uo[a]->data[f] = us[a]->data[f];
            }
        });
    }
    b.rigidBodies.clear();
    b.rigidBodyOf.assign(b.rigidOwner.size(), -1);
    b.shapes.resize(solids.size());
    for (std::size_t o = 1; o < b.rigidOwner.size(); ++o) {
      if (!b.rigidOwner[o]) continue;
      const Entity e = solids[o - 1];
      const SolidMesh& sm = w.require<SolidMesh>(e);
      const SolidMotion& m = w.require<SolidMotion>(e);
      const MaterialLevelSet& ls = w.require<MaterialLevelSet>(e);
      // Melted away (nothing enclosed): no body, as in the dynamics.
      if (sm.surface.triangles.empty() || !(sm.volume > 1e-12) || m.rigid.size() < 16 || sm.velocity.size() != sm.world.size()) continue;
      CouplingBuffers::RigidShape& sd = b.shapes[o - 1];
      if (sd.version != sm.version || !sd.sdf) {
        sd.sdf = std::make_shared<RigidSdf>(rigidSdf(ls));
        sd.mass = surfaceMassProperties(sm.surface.vertices, sm.surface.triangles, ls.def.dynamics.density);
        sd.area = surfaceArea(sm.surface.vertices, sm.surface.triangles);
        sd.version = sm.version;
      }
      const MassProperties& mp = sd.mass;
      const Vec3d xr(m.rigid[0], m.rigid[1], m.rigid[2]), cOld(m.rigid[13], m.rigid[14], m.rigid[15]);
      const Eigen::Quaterniond q = Eigen::Quaterniond(m.rigid[3], m.rigid[4], m.rigid[5], m.rigid[6]).normalized();
      const Eigen::Matrix3d R = q.toRotationMatrix();
      RigidCouplingBody body;
      body.centre = xr + R * (mp.centre - cOld);
      body.mass = mp.mass;
      body.inertia = R * mp.inertia * R.transpose();
      // u_old: the velocity predicted over the substep without the fluid's pressure, as rasterize's.
      std::vector<Vec3d> nodeV(sm.velocity.size());
      const CouplingForces* cf = w.get<CouplingForces>(e);
      const bool accel = predict.enabled && cf && cf->nodeAccel.size() == 3 * nodeV.size();
      for (std::size_t i = 0; i < nodeV.size(); ++i) {
        nodeV[i] = sm.velocity[i].cast<double>();
        if (accel) nodeV[i] += ctx.dt * Vec3d(cf->nodeAccel[3 * i], cf->nodeAccel[3 * i + 1], cf->nodeAccel[3 * i + 2]);
        else if (predict.enabled) nodeV[i] += ctx.dt * predict.gravity;
      }
      fitRigidVelocity(sm.world, nodeV, body.centre, body.velocity, body.omega);
      body.lo = Vec3d::Constant(1e300);
      body.hi = Vec3d::Constant(-1e300);
      for (const Vec3f& x : sm.surfaceWorld) {
        body.lo = body.lo.cwiseMin(x.cast<double>());
        body.hi = body.hi.cwiseMax(x.cast<double>());
      }
      const std::shared_ptr<const RigidSdf> sdf = sd.sdf;
      const Eigen::Quaterniond qi = q.conjugate();
      body.distance = [sdf, qi, xr, cOld](const Vec3d& x) { return rigidSdfDistance(*sdf, cOld + qi * (x - xr)); };
      // The faces share the volume the weight is computed from (RigidCouplingBody::volume says why).
      body.volume = mp.volume;
      body.area = sd.area;
      b.rigidBodyOf[o] = int(b.rigidBodies.size());
      b.rigidBodies.push_back(std::move(body));
    }
    addRigidCouplingBodies(g, dom.boundary, rhoRef, b.rigidBodies, b.kind, b.weights, b.u, b.v, b.w, b.rigidTerms);
    // Cloth: its nodes' velocities in the solve too, through the faces it closes.
    b.shellTerms.clear();
    b.shellTermNode.clear();
    b.shellRanges.clear();
    const std::vector<Entity>& shells = w.owners<ShellMotion>();
    b.cloth.resize(shells.size());
    for (std::size_t s = 0; s < shells.size(); ++s) {
      const Entity e = shells[s];
      const CouplingForces* cf = w.get<CouplingForces>(e);
      const ShellLevelSet& ls = w.require<ShellLevelSet>(e);
      const SolidShell& sh = w.require<SolidShell>(e);
      const ShellMotion& m = w.require<ShellMotion>(e);
      const std::size_t nodes = sh.mesh.nodeCount();
      if (!cf || !ls.def.cloth || sh.shell.triangles.empty() || m.x.size() != 3 * nodes || m.v.size() != m.x.size()) continue;
      CouplingBuffers::Cloth& cc = b.cloth[s];
      if (cc.version != sh.version) {
        cc.body = makeClothFromShell(sh.mesh, ls.def.center, ls.def.uAxis, ls.def.vAxis, ls.def.cloth->density);
        pinNodes(*ls.def.cloth, sh.mesh, cc.body.pinned);
        cc.version = sh.version;
      }
      std::vector<double> mass(nodes);
      std::vector<Vec3d> vpred(nodes);
      std::vector<Vec3f> x(nodes);
      const bool accel = predict.enabled && cf->nodeAccel.size() == 3 * nodes;
      for (std::size_t i = 0; i < nodes; ++i) {
        x[i] = Vec3f(float(m.x[3 * i]), float(m.x[3 * i + 1]), float(m.x[3 * i + 2]));
        const bool held = cc.body.pinned[i] != 0;
        mass[i] = held ? 0.0 : cc.body.mass[i];
        vpred[i] = held ? Vec3d::Zero() : Vec3d(m.v[3 * i], m.v[3 * i + 1], m.v[3 * i + 2]);
        if (held) continue;
        if (accel) vpred[i] += ctx.dt * Vec3d(cf->nodeAccel[3 * i], cf->nodeAccel[3 * i + 1], cf->nodeAccel[3 * i + 2]);
        else if (predict.enabled) vpred[i] += ctx.dt * predict.gravity;
      }
      const std::vector<Vec3f> positions = interpolateToShell(sh.shell, x);
      b.shellHits.clear();
      for (int a = 0; a < 3; ++a) {
        crossedFaces(g, a, positions, sh.shell.triangles, b.faceHits, b.crossings);
        for (const FaceHit& h : b.faceHits) {
          ShellFaceHit sf;
          sf.axis = a;
          sf.face = h.face;
          const auto& tri = sh.shell.triangles[h.triangle];
          for (int k = 0; k < 3; ++k) {
            const std::size_t vtx = std::size_t(tri[std::size_t(k)]);
            const double t = sh.shell.vertexT[vtx];
            const auto& edge = sh.shell.vertexEdge[vtx];
            sf.node[std::size_t(sf.count)] = std::uint32_t(edge[0]);
            sf.weight[std::size_t(sf.count++)] = double(h.bary[std::size_t(k)]) * (1.0 - t);
            sf.node[std::size_t(sf.count)] = std::uint32_t(edge[1]);
            sf.weight[std::size_t(sf.count++)] = double(h.bary[std::size_t(k)]) * t;
          }
          b.shellHits.push_back(sf);
        }
      }
      const std::size_t first = b.shellTerms.size();
      addShellCouplingNodes(g, b.kind, rhoRef, b.shellHits, mass, vpred, b.u, b.v, b.w, b.shellTerms, b.shellTermNode);
      b.shellRanges.push_back({e, {first, b.shellTerms.size()}});
    }
    b.solveTerms = b.rigidTerms;
    b.solveTerms.insert(b.solveTerms.end(), b.shellTerms.begin(), b.shellTerms.end());
    CouplingSolveInput in;
    in.rigid = &b.solveTerms;
    in.sheetNodes = !b.shellTerms.empty();
    in.grid = &g;
    in.kind = &b.kind;
    in.boundary = dom.boundary;
    in.weights = &b.weights;
    in.u = &b.u;
    in.v = &b.v;
    in.w = &b.w;
    in.liquidPhi = phi ? &b.phi : nullptr;
    in.divergenceSource = &w.require<DivergenceSource>(fluid).value;
    in.dt = ctx.dt;
    in.density = rhoRef;
    const MgpcgStats st = solveCouplingPressure(in, opt, b.solve, b.pressure);
    SolverStats& ss = w.require<SolverStats>(fluid);
    ss.couplingIterations = st.iterations;
    ss.couplingResidual = st.relativeResidual;
    // The coupling solve has the projection's iteration limit and tolerance (fluid.pressure), and the
    // same policy when it runs out of iterations: counted for stats.jsonl, or the bake stops.
    const bool unconverged = st.finite && pressureSolveUnconverged(st.converged, st.relativeResidual, opt.tolerance);
    if (unconverged && failUnconverged)
      throw std::runtime_error(unconvergedMessage("the coupling pressure solve", st.iterations, st.relativeResidual, opt.tolerance));
    ss.couplingUnconverged = unconverged ? 1 : 0;
    ss.couplingUnconvergedResidual = unconverged ? st.relativeResidual : 0.0;
    b.sampler.build(in, b.pressure, phi);
    // Each sheet's nodes: dx^2 sum p J, per mesh node.
    for (const auto& [e, range] : b.shellRanges) {
      CouplingForces& cf = w.require<CouplingForces>(e);
      cf.nodeForce.assign(3 * w.require<SolidShell>(e).mesh.nodeCount(), 0.0);
      for (std::size_t t = range[0]; t < range[1]; ++t) {
        const RigidWrench f = rigidCouplingWrench(g, b.shellTerms[t], b.pressure);
        for (int k = 0; k < 3; ++k) cf.nodeForce[3 * std::size_t(b.shellTermNode[t]) + std::size_t(k)] = f.force[k];
      }
    }
    // Each moving solid's forces. Solved rigid: the solve's own force and torque, dx^2 sum p J. Deformable:
    // the pressure as an acceleration of their material (pressureAccelerations says why). Other rigid
    // bodies: the surface integral of the paper, through the embedding weights to the mesh nodes.
    for (std::size_t o = 1; o <= solids.size(); ++o) {
      const Entity e = solids[o - 1];
      CouplingForces* cfp = w.get<CouplingForces>(e);
      if (!cfp) continue;
      CouplingForces& cf = *cfp;
      const SolidMesh& sm = w.require<SolidMesh>(e);
      const SolidDynamicsDef& dyn = w.require<MaterialLevelSet>(e).def.dynamics;
      cf.nodeForce.clear();
      cf.nodeFluidAccel.clear();
      cf.wrench.clear();
      if (dyn.kind == SolidMotionKind::Deformable) {
        pressureAccelerations(b.sampler, b.kind, g, dyn.density, sm.world, cf.nodeFluidAccel);
        continue;
      }
      if (o < b.rigidOwner.size() && b.rigidOwner[o]) {
        const int r = b.rigidBodyOf[o];
        if (r < 0) continue;  // melted away: no body, no force
        const RigidWrench f = rigidCouplingWrench(g, b.rigidTerms[std::size_t(r)], b.pressure);
        const Vec3d& c = b.rigidBodies[std::size_t(r)].centre;
        cf.wrench = {f.force.x(), f.force.y(), f.force.z(), f.torque.x(), f.torque.y(), f.torque.z(), c.x(), c.y(), c.z()};
        continue;
      }
      surfacePressureForces(b.sampler, sm.surfaceWorld, sm.surface.triangles, b.vertexForce);
      cf.nodeForce.assign(3 * sm.mesh.nodeCount(), 0.0);
      for (std::size_t s = 0; s < b.vertexForce.size(); ++s) {
        const auto& t = sm.mesh.tets[std::size_t(sm.surface.vertexElement[s])];
        const auto& bary = sm.surface.vertexBary[s];
        for (int a = 0; a < 4; ++a)
          for (int k = 0; k < 3; ++k)
            cf.nodeForce[3 * std::size_t(t[std::size_t(a)]) + std::size_t(k)] += double(bary[std::size_t(a)]) * b.vertexForce[s][k];
      }
    }
  };
  return d;
}

void createCouplingEntities(World& world, const SceneDef& scene) {
  if (resolvedCoupling(scene) != CouplingKind::TwoWay || !solidsBoundFluid(scene)) return;
  for (const Entity e : world.owners<SolidMotion>()) world.add(e, CouplingForces{});
  for (const Entity e : world.owners<ShellMotion>()) world.add(e, CouplingForces{});
}

void registerCouplingSystems(Schedule& schedule, const SceneDef& scene, Entity fluid) {
  if (resolvedCoupling(scene) != CouplingKind::TwoWay || !solidsBoundFluid(scene)) return;
  schedule.add(makeCouplingPressureSystem(scene, fluid));
}

SystemDesc makeRasterizeSolidsSystem(const SceneDef& scene, Entity fluid) {
  SystemDesc d;
  d.name = "rasterize_solids";
  d.access.read<FluidDomain>().read<SolidMesh>().read<SolidShell>().read<ShellMotion>().write<SolidBoundary>();
  const std::vector<KinematicObject> objects = kinematicObjects(scene);
  auto buf = std::make_shared<RasterBuffers>();
  d.run = [=](World& w, const StepContext& ctx) {
    // Where the dynamics left the solids: the end of this substep.
    rasterize(w, w.require<FluidDomain>(fluid), objects, ctx.time + ctx.dt, ctx.time, ctx.time + ctx.dt, {}, *buf,
              w.require<SolidBoundary>(fluid), nullptr);
  };
  return d;
}

}  // namespace mb
