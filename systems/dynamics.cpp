// Solid dynamics in the engine (paper section V): deformable solids are finite elements on their
// red-green mesh, rigid solids one body each with mass properties from the embedded surface, cloth
// shells a membrane with bending on theirs; all collide with the scene's kinematic objects through the
// embedded boundary, rigid bodies with each other and cloth with itself. The bodies the numerics step
// are rebuilt from the meshes when a mesh changes and take their positions and velocities from the
// State components (SolidMotion, ShellMotion) every substep, so a resumed run steps exactly the same.
#include <algorithm>
#include <cmath>
#include <memory>
#include <numbers>
#include <stdexcept>

#include "components/coupling_forces.h"
#include "components/material_level_set.h"
#include "components/shell.h"
#include "components/solid_mesh.h"
#include "components/solid_motion.h"
#include "engine/dynamics/cloth.h"
#include "engine/dynamics/fem.h"
#include "engine/dynamics/rigid.h"
#include "engine/mesh/marching_tets.h"
#include "systems/fluid_systems.h"
#include "systems/solid_systems.h"

namespace mb {

namespace {

// Newton iterations of the implicit FEM step: the contact active set needs about three to settle at
// frame-sized steps (fem.h, FemParams::contactPenalty).
constexpr int kFemNewtonIterations = 3;
// The contact penalty relative to a node's diagonal: 1e2 holds a resting torus's surface on the ground
// to ~1e-4 of an element per step and needs half the CG iterations of 1e3 (the penalty couples an
// element's four nodes, which block-Jacobi preconditioning does not see).
constexpr double kFemContactPenalty = 1e2;
// Sweeps of the polar decomposition for an element without a warm start (after a remesh).
constexpr int kColdRotationIterations = 20;


std::vector<Vec3d> unflatten(const std::vector<double>& a) {
  std::vector<Vec3d> out(a.size() / 3);
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = Vec3d(a[3 * i], a[3 * i + 1], a[3 * i + 2]);
  return out;
}

void flatten(const std::vector<Vec3d>& a, std::vector<double>& out) {
  out.resize(3 * a.size());
  for (std::size_t i = 0; i < a.size(); ++i)
    for (int d = 0; d < 3; ++d) out[3 * i + std::size_t(d)] = a[i][d];
}

// World positions of the nodes and the surface carried by them, and the enclosed volume.
void placeSolid(SolidMesh& sm, const std::vector<Vec3d>& x, const std::vector<Vec3d>& v) {
  sm.world.resize(x.size());
  sm.velocity.resize(v.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    sm.world[i] = x[i].cast<float>();
    sm.velocity[i] = v[i].cast<float>();
  }
  sm.surfaceWorld.resize(sm.surface.vertices.size());
  for (std::size_t s = 0; s < sm.surface.vertices.size(); ++s) {
    const auto& t = sm.mesh.tets[std::size_t(sm.surface.vertexElement[s])];
    const auto& b = sm.surface.vertexBary[s];
    Vec3d p = Vec3d::Zero();
    for (int a = 0; a < 4; ++a) p += double(b[a]) * x[std::size_t(t[a])];
    sm.surfaceWorld[s] = p.cast<float>();
  }
  sm.volume = enclosedVolume(sm.surfaceWorld, sm.surface.triangles);
}

FemMaterial femMaterial(const SolidDynamicsDef& d) {
  FemMaterial m;
  m.youngsModulus = d.youngsModulus;
  m.poissonRatio = d.poissonRatio;
  m.density = d.density;
  m.massDamping = d.massDamping;
  m.stiffnessDamping = d.stiffnessDamping;
  m.friction = d.friction;
  return m;
}

}  // namespace

// The rigid body's signed distance in material space: the analytic shape while nothing melts it, else
// the material level set sampled at its lattice points (a cell-centred grid whose cell centres are the
// points, so the rigid solver's trilinear lookup reads phi exactly there).
RigidSdf rigidSdf(const MaterialLevelSet& ls) {
  RigidSdf s;
  const SolidDef& d = ls.def;
  if (d.meltRate == 0 && d.meltCoefficient == 0) {
    s.analytic = true;
    s.shape = d.shape;
    return s;
  }
  s.analytic = false;
  const Vec3i n = ls.phi.dims;
  s.grid.nx = n.x();
  s.grid.ny = n.y();
  s.grid.nz = n.z();
  s.grid.dx = ls.lattice.unit();
  s.grid.origin = ls.lattice.origin - Vec3d::Constant(0.5 * s.grid.dx);
  s.phi.resize(n.x(), n.y(), n.z());
  for (int k = 0; k < n.z(); ++k)
    for (int j = 0; j < n.y(); ++j)
      for (int i = 0; i < n.x(); ++i) s.phi(i, j, k) = ls.phi.atClamped(Vec3i(i, j, k));
  return s;
}

namespace {

struct FemCache {
  std::uint64_t version = ~std::uint64_t(0);
  FemBody body;
  FemWorkspace ws;
};

struct RigidCache {
  std::uint64_t version = ~std::uint64_t(0);
  RigidSdf sdf;
  std::vector<Vec3d> surface;  ///< embedded surface vertices, material space
};

struct DynamicsBuffers {
  std::vector<std::unique_ptr<FemCache>> fem;  ///< per solid entity (indexed like owners<SolidMotion>)
  std::vector<RigidCache> rigid;
  RigidBodies bodies;
  RigidWorkspace rigidWs;
};

// One implicit step of a deformable solid; contact at its embedded surface's vertices.
void stepDeformable(World& w, Entity e, FemCache& c, const std::vector<KinematicObject>& objects, const Vec3d& gravity,
                    const StepContext& ctx) {
  const MaterialLevelSet& ls = w.require<MaterialLevelSet>(e);
  SolidMesh& sm = w.require<SolidMesh>(e);
  SolidMotion& m = w.require<SolidMotion>(e);
  FemBody& b = c.body;
  if (c.version != sm.version) {
    b = makeFemBody(sm.mesh, femMaterial(ls.def.dynamics));
    b.contactTet.assign(sm.surface.vertexElement.begin(), sm.surface.vertexElement.end());
    b.contactBary.resize(sm.surface.vertexBary.size());
    for (std::size_t s = 0; s < b.contactBary.size(); ++s)
      for (int a = 0; a < 4; ++a) b.contactBary[s][a] = sm.surface.vertexBary[s][a];
    c.version = sm.version;
  }
  if (m.x.size() != 3 * b.nodeCount() || m.v.size() != m.x.size())
    throw std::runtime_error("solid '" + w.name(e) + "': its motion does not match its mesh");
  b.x = unflatten(m.x);
  b.v = unflatten(m.v);
  if (m.rotation.size() == 4 * b.tetCount()) {
    for (std::size_t t = 0; t < b.tetCount(); ++t)
      b.rotation[t] = Eigen::Quaterniond(m.rotation[4 * t], m.rotation[4 * t + 1], m.rotation[4 * t + 2], m.rotation[4 * t + 3]);
  } else {
    // After a remesh: the rotations of the deformed elements from scratch (they were identity at rest).
    for (std::size_t t = 0; t < b.tetCount(); ++t) {
      Eigen::Matrix3d Ds;
      for (int k = 0; k < 3; ++k) Ds.col(k) = b.x[std::size_t(b.tets[t][k + 1])] - b.x[std::size_t(b.tets[t][0])];
      b.rotation[t] = Eigen::Quaterniond::Identity();
      extractRotation(Ds * b.DmInv[t], b.rotation[t], kColdRotationIterations);
    }
  }
  // The fluid's coupling pressure (paper section VIII) as an impulse dt a on each node before the implicit
  // step (a the material's acceleration from it, CouplingForces::nodeFluidAccel): backward Euler with the
  // force m a in its right-hand side is the same step.
  CouplingForces* cf = w.get<CouplingForces>(e);
  std::vector<Vec3d> v0;
  const bool forced = cf && cf->nodeFluidAccel.size() == 3 * b.nodeCount();
  if (cf) {
    v0 = b.v;
    if (forced)
      for (std::size_t i = 0; i < b.nodeCount(); ++i)
        for (int k = 0; k < 3; ++k) b.v[i][k] += ctx.dt * cf->nodeFluidAccel[3 * i + std::size_t(k)];
  }
  FemParams p;
  p.gravity = gravity;
  p.newtonIterations = kFemNewtonIterations;
  p.linearWithoutContact = true;
  p.contactPenalty = kFemContactPenalty;
  p.time = ctx.time;
  const FemStepStats st = stepFem(b, p, objects, ctx.dt, c.ws);
  if (st.solverFailed)
    throw std::runtime_error("solid_dynamics: the implicit step of solid '" + w.name(e) + "' did not converge");
  // What the step did besides the coupling force, for the next coupling solve's u_old.
  if (cf) {
    cf->nodeAccel.resize(3 * b.nodeCount());
    for (std::size_t i = 0; i < b.nodeCount(); ++i)
      for (int k = 0; k < 3; ++k)
        cf->nodeAccel[3 * i + std::size_t(k)] =
            (b.v[i][k] - v0[i][k]) / ctx.dt - (forced ? cf->nodeFluidAccel[3 * i + std::size_t(k)] : 0.0);
  }
  flatten(b.x, m.x);
  flatten(b.v, m.v);
  m.rotation.resize(4 * b.tetCount());
  for (std::size_t t = 0; t < b.tetCount(); ++t) {
    const Eigen::Quaterniond& q = b.rotation[t];
    m.rotation[4 * t] = q.w();
    m.rotation[4 * t + 1] = q.x();
    m.rotation[4 * t + 2] = q.y();
    m.rotation[4 * t + 3] = q.z();
  }
  placeSolid(sm, b.x, b.v);
}

// World positions and velocities of a rigid solid's nodes from its body state.
void placeRigid(SolidMesh& sm, const std::vector<double>& r) {
  const SolidPlacement p = rigidPlacement(r);
  std::vector<Vec3d> X(sm.mesh.nodeCount()), V(sm.mesh.nodeCount());
  for (std::size_t i = 0; i < X.size(); ++i) {
    const Vec3d arm = p.q * (sm.mesh.nodeMaterial[i].cast<double>() - p.c);
    X[i] = p.x + arm;
    V[i] = p.v + p.omega.cross(arm);
  }
  placeSolid(sm, X, V);
}

// m^3 below which a melting rigid solid is gone (a tenth of a millimetre cubed): its mass properties would
// be those of a sliver, and at zero volume they do not exist.
constexpr double kGoneVolume = 1e-12;

// All rigid solids in one step (they collide with each other): bodies are assembled from the current
// embedded surfaces (mass properties follow melting) and the State, stepped, and written back.
void stepRigid(World& w, const std::vector<Entity>& rigid, DynamicsBuffers& buf, const std::vector<KinematicObject>& objects,
               const Vec3d& gravity, const StepContext& ctx) {
  RigidBodies& B = buf.bodies;
  B = RigidBodies{};
  // A solid that has melted away (its embedded surface encloses nothing) is no body any more: it keeps
  // its last State and takes no part in the step. Body k is rigid[live[k]].
  std::vector<std::size_t> live;
  for (std::size_t r = 0; r < rigid.size(); ++r) {
    const SolidMesh& sm = w.require<SolidMesh>(rigid[r]);
    if (!sm.surface.triangles.empty() && sm.volume > kGoneVolume) live.push_back(r);
  }
  for (const std::size_t r : live) {
    const Entity e = rigid[r];
    const MaterialLevelSet& ls = w.require<MaterialLevelSet>(e);
    const SolidMesh& sm = w.require<SolidMesh>(e);
    const SolidMotion& m = w.require<SolidMotion>(e);
    RigidCache& c = buf.rigid[r];
    if (c.version != sm.version) {
      c.sdf = rigidSdf(ls);
      c.surface.resize(sm.surface.vertices.size());
      for (std::size_t s = 0; s < c.surface.size(); ++s) c.surface[s] = sm.surface.vertices[s].cast<double>();
      c.version = sm.version;
    }
    const Vec3d x(m.rigid[0], m.rigid[1], m.rigid[2]), cOld(m.rigid[13], m.rigid[14], m.rigid[15]);
    const Eigen::Quaterniond q(m.rigid[3], m.rigid[4], m.rigid[5], m.rigid[6]);
    const SolidDynamicsDef& d = ls.def.dynamics;
    // Material point p sits at x + R (p - c): the frame translation x - R c places the (possibly new,
    // after melting) centre of mass where the material carries it, and v follows to that point.
    const int id = addRigidBody(B, c.surface, sm.surface.triangles, c.sdf, d.density, d.friction, d.restitution, q, x - (q * cOld));
    const Vec3d omega(m.rigid[10], m.rigid[11], m.rigid[12]);
    B.omega[std::size_t(id)] = omega;
    B.v[std::size_t(id)] = Vec3d(m.rigid[7], m.rigid[8], m.rigid[9]) + omega.cross(B.x[std::size_t(id)] - x);
  }
  // The fluid's coupling force and torque (paper section VIII: summed over the surface triangles; the
  // nodal forces carry them exactly, the embedding weights reproducing every point) as an impulse before
  // the step.
  std::vector<Vec3d> dV(live.size(), Vec3d::Zero()), dW(live.size(), Vec3d::Zero());
  std::vector<Vec3d> v0(B.v), w0(B.omega);
  for (std::size_t r = 0; r < live.size(); ++r) {
    const CouplingForces* cf = w.get<CouplingForces>(rigid[live[r]]);
    const SolidMesh& sm = w.require<SolidMesh>(rigid[live[r]]);
    if (!cf) continue;
    Vec3d F = Vec3d::Zero(), T = Vec3d::Zero();
    if (cf->wrench.size() == 9) {
      // Force and torque of the rigid coupling solve, the torque moved to this body's centre of mass.
      F = Vec3d(cf->wrench[0], cf->wrench[1], cf->wrench[2]);
      T = Vec3d(cf->wrench[3], cf->wrench[4], cf->wrench[5]) +
          (Vec3d(cf->wrench[6], cf->wrench[7], cf->wrench[8]) - B.x[r]).cross(F);
    } else if (cf->nodeForce.size() == 3 * sm.world.size()) {
      for (std::size_t i = 0; i < sm.world.size(); ++i) {
        const Vec3d f(cf->nodeForce[3 * i], cf->nodeForce[3 * i + 1], cf->nodeForce[3 * i + 2]);
        F += f;
        T += (sm.world[i].cast<double>() - B.x[r]).cross(f);
      }
    } else {
      continue;
    }
    const Eigen::Matrix3d R = B.q[r].normalized().toRotationMatrix();
    dV[r] = ctx.dt * F / B.mass[r];
    dW[r] = ctx.dt * (R * B.inertiaBody[r].inverse() * R.transpose() * T);
    B.v[r] += dV[r];
    B.omega[r] += dW[r];
  }
  RigidParams p;
  p.gravity = gravity;
  p.time = ctx.time;
  stepRigidBodies(B, p, objects, ctx.dt, buf.rigidWs);
  for (std::size_t r = 0; r < live.size(); ++r) {
    SolidMotion& m = w.require<SolidMotion>(rigid[live[r]]);
    const Vec3d& x = B.x[r];
    const Eigen::Quaterniond q = B.q[r].normalized();
    const Vec3d& c = B.sdfOffset[r];
    m.rigid = {x.x(), x.y(), x.z(), q.w(), q.x(), q.y(), q.z(), B.v[r].x(), B.v[r].y(), B.v[r].z(),
               B.omega[r].x(), B.omega[r].y(), B.omega[r].z(), c.x(), c.y(), c.z()};
    SolidMesh& sm = w.require<SolidMesh>(rigid[live[r]]);
    placeRigid(sm, m.rigid);
    // The step's acceleration besides the coupling force, as a field at the nodes where they now are.
    if (CouplingForces* cf = w.get<CouplingForces>(rigid[live[r]])) {
      const Vec3d a = (B.v[r] - v0[r] - dV[r]) / ctx.dt, alpha = (B.omega[r] - w0[r] - dW[r]) / ctx.dt;
      cf->nodeAccel.resize(3 * sm.world.size());
      for (std::size_t i = 0; i < sm.world.size(); ++i) {
        const Vec3d ai = a + alpha.cross(sm.world[i].cast<double>() - x);
        for (int k = 0; k < 3; ++k) cf->nodeAccel[3 * i + std::size_t(k)] = ai[k];
      }
    }
  }
}

struct ClothCache {
  std::uint64_t version = ~std::uint64_t(0);
  ClothBody body;
  ClothWorkspace ws;
};


}  // namespace

// Pins: the nodes within pinRadius of each pin's material point, or the nearest node to it, while the
// sheet is there: a pin holds only if a node of the material (phi <= 0) lies within pinRadius, or two
// finest lattice squares, of it. Once the material around a pin has burnt away it holds nothing and the
// sheet falls from it (paper Fig. 1).
void pinNodes(const ClothDef& c, const TriMesh& mesh, std::vector<std::uint8_t>& pinned) {
  const double reach = std::max(c.pinRadius, 2.0 * mesh.lattice.cellSize(mesh.lattice.maxDepth));
  for (const Vec3d& pin : c.pins) {
    const Vec2d q(pin.x(), pin.y());
    std::size_t nearest = 0;
    double best = 1e300;
    bool held = false;
    for (std::size_t i = 0; i < mesh.nodeCount(); ++i) {
      const double d = (mesh.nodeMaterial[i].cast<double>() - q).norm();
      held = held || (mesh.nodePhi[i] <= 0 && d <= reach);
      if (d < best) { best = d; nearest = i; }
    }
    if (!held) continue;
    for (std::size_t i = 0; i < mesh.nodeCount(); ++i)
      if ((mesh.nodeMaterial[i].cast<double>() - q).norm() <= c.pinRadius) pinned[i] = 1;
    pinned[nearest] = 1;
  }
}

namespace {

ClothParams clothParams(const ClothDef& c, const Vec3d& gravity) {
  ClothParams p;
  p.gravity = gravity;
  p.stretchStiffness = c.stretchStiffness;
  p.poissonRatio = c.poissonRatio;
  p.bendingStiffness = c.bendingStiffness;
  p.massDamping = c.massDamping;
  p.stiffnessDamping = c.stiffnessDamping;
  p.collision.thickness = c.thickness;
  p.collision.obstacleThickness = c.thickness;
  p.collision.friction = c.friction;
  p.collision.selfCollision = c.selfCollision;
  return p;
}

void stepShell(World& w, Entity e, ClothCache& c, const std::vector<KinematicObject>& objects, const Vec3d& gravity,
               const StepContext& ctx) {
  const ShellLevelSet& ls = w.require<ShellLevelSet>(e);
  SolidShell& sh = w.require<SolidShell>(e);
  ShellMotion& m = w.require<ShellMotion>(e);
  const ClothDef& def = *ls.def.cloth;
  ClothBody& b = c.body;
  if (c.version != sh.version) {
    b = makeClothFromShell(sh.mesh, ls.def.center, ls.def.uAxis, ls.def.vAxis, def.density);
    pinNodes(def, sh.mesh, b.pinned);
    c.version = sh.version;
  }
  if (m.x.size() != 3 * b.vertexCount() || m.v.size() != m.x.size())
    throw std::runtime_error("shell '" + w.name(e) + "': its motion does not match its mesh");
  b.x = unflatten(m.x);
  b.v = unflatten(m.v);
  // The implicit solve starts from the last step's velocity change (State, so a resume is exact).
  prepareClothWorkspace(b, c.ws);
  if (m.dv.size() == m.x.size()) c.ws.dv = unflatten(m.dv);
  else c.ws.dv.clear();
  std::vector<ShapeDef> obstacles;
  for (const KinematicObject& o : objects) obstacles.push_back(kinematicShapeAt(o, ctx.time + ctx.dt));
  // Two-way: the coupling solve's force on each node as an impulse before the step (as for the rigid
  // bodies); after it, each node's acceleration from everything else, the next solve's prediction.
  CouplingForces* cf = w.get<CouplingForces>(e);
  std::vector<Vec3d> v0, dvFluid;
  if (cf) {
    v0 = b.v;
    dvFluid.assign(b.vertexCount(), Vec3d::Zero());
    if (cf->nodeForce.size() == 3 * b.vertexCount())
      for (std::size_t i = 0; i < b.vertexCount(); ++i) {
        if (b.pinned[i] || !(b.mass[i] > 0)) continue;
        dvFluid[i] = ctx.dt / b.mass[i] * Vec3d(cf->nodeForce[3 * i], cf->nodeForce[3 * i + 1], cf->nodeForce[3 * i + 2]);
        b.v[i] += dvFluid[i];
      }
  }
  stepCloth(b, clothParams(def, gravity), obstacles, ctx.dt, c.ws);
  if (cf) {
    cf->nodeAccel.resize(3 * b.vertexCount());
    for (std::size_t i = 0; i < b.vertexCount(); ++i) {
      const Vec3d a = (b.v[i] - v0[i] - dvFluid[i]) / ctx.dt;
      for (int k = 0; k < 3; ++k) cf->nodeAccel[3 * i + std::size_t(k)] = a[k];
    }
  }
  flatten(b.x, m.x);
  flatten(b.v, m.v);
  if (c.ws.dv.size() == b.vertexCount()) flatten(c.ws.dv, m.dv);
  else m.dv.clear();
  placeShellFromMotion(w, e);
}

}  // namespace

std::vector<KinematicObject> kinematicObjects(const SceneDef& scene) {
  std::vector<KinematicObject> out;
  for (const KinematicDef& k : scene.kinematics) {
    KinematicObject o;
    o.shape = k.shape;
    o.friction = k.friction;
    for (const auto& [t, off] : k.path) o.path.push_back({t, off});
    out.push_back(std::move(o));
  }
  return out;
}

std::vector<KinematicObject> domainWallObjects(const FluidDef& fluid) {
  std::vector<KinematicObject> out;
  const GridShape g = fluid.shape();
  const Vec3d lo = g.origin, hi = g.origin + g.size();
  for (int side = 0; side < 6; ++side) {
    if (fluid.boundary[side] != BoundaryKind::Wall) continue;
    const int d = side / 2;
    const bool low = side % 2 == 0;
    KinematicObject o;
    o.shape.kind = ShapeKind::Plane;
    o.shape.center = low ? lo : hi;
    o.shape.axis = Vec3d::Zero();
    o.shape.axis[d] = low ? 1.0 : -1.0;  // the plane's outward normal points into the domain
    o.friction = 0.0;                    // contact takes the larger coefficient: the solid's own
    out.push_back(std::move(o));
  }
  return out;
}

void checkSolidsInsideDomainWalls(World& world, const SceneDef& scene) {
  if (!solidsBoundFluid(scene)) return;
  const std::vector<KinematicObject> walls = domainWallObjects(scene.fluid);
  // A surface point behind a wall would meet it as a contact as deep as the distance: the penalty would
  // throw the body across the domain in one step. A hundredth of a cell allows a body resting on a wall.
  const double tolerance = 0.01 * scene.fluid.shape().dx;
  const auto check = [&](const std::vector<Vec3f>& points, const std::string& path) {
    std::size_t w = 0;  // domainWallObjects makes one plane per wall side, in side order
    for (int side = 0; side < 6; ++side) {
      if (scene.fluid.boundary[std::size_t(side)] != BoundaryKind::Wall) continue;
      const KinematicObject& wall = walls[w++];
      double deepest = 0.0;
      for (const Vec3f& p : points) deepest = std::min(deepest, signedDistance(wall.shape, p.cast<double>()));
      if (deepest < -tolerance)
        throw SceneError(path, "starts " + std::to_string(-deepest) + " m beyond the fluid domain's " + kSideNames[side] +
                                   " wall (/fluid/boundary), which the moving solids collide with; move it inside or make that side open");
    }
  };
  for (const Entity e : world.owners<SolidMotion>()) {
    const std::string& name = world.require<MaterialLevelSet>(e).def.name;
    for (std::size_t i = 0; i < scene.solids.size(); ++i)
      if (scene.solids[i].name == name) check(world.require<SolidMesh>(e).surfaceWorld, "/solids/" + std::to_string(i));
  }
  for (const Entity e : world.owners<ShellMotion>()) {
    const std::string& name = world.require<ShellLevelSet>(e).def.name;
    for (std::size_t i = 0; i < scene.shells.size(); ++i)
      if (scene.shells[i].name == name) check(world.require<SolidShell>(e).nodeWorld, "/shells/" + std::to_string(i));
  }
}

SolidPlacement rigidPlacement(const std::vector<double>& r) {
  SolidPlacement p;
  p.x = Vec3d(r[0], r[1], r[2]);
  p.q = Eigen::Quaterniond(r[3], r[4], r[5], r[6]);
  p.v = Vec3d(r[7], r[8], r[9]);
  p.omega = Vec3d(r[10], r[11], r[12]);
  p.c = Vec3d(r[13], r[14], r[15]);
  return p;
}

void placeSolidFromMotion(World& w, Entity e) {
  const SolidMotion* m = w.get<SolidMotion>(e);
  if (!m) return;
  SolidMesh& sm = w.require<SolidMesh>(e);
  if (!m->rigid.empty()) placeRigid(sm, m->rigid);
  else if (m->x.size() == 3 * sm.mesh.nodeCount() && m->v.size() == m->x.size()) placeSolid(sm, unflatten(m->x), unflatten(m->v));
}

void placeShellFromMotion(World& w, Entity e) {
  const ShellMotion* m = w.get<ShellMotion>(e);
  if (!m) return;
  SolidShell& sh = w.require<SolidShell>(e);
  if (m->x.size() != 3 * sh.mesh.nodeCount() || m->v.size() != m->x.size()) return;
  sh.nodeWorld.resize(sh.mesh.nodeCount());
  sh.velocity.resize(sh.mesh.nodeCount());
  for (std::size_t i = 0; i < sh.mesh.nodeCount(); ++i) {
    sh.nodeWorld[i] = Vec3f(float(m->x[3 * i]), float(m->x[3 * i + 1]), float(m->x[3 * i + 2]));
    sh.velocity[i] = Vec3f(float(m->v[3 * i]), float(m->v[3 * i + 1]), float(m->v[3 * i + 2]));
  }
  sh.shellWorld = interpolateToShell(sh.shell, sh.nodeWorld);
}

void transferMotion(const NodeTransfer& tr, const std::vector<Vec3d>& newMaterial, std::vector<double>& x,
                    std::vector<double>& v) {
  const std::vector<Vec3d> X0 = unflatten(x), V0 = unflatten(v);
  std::vector<Vec3d> X, V;
  applyNodeTransfer(tr, X0, X);
  applyNodeTransfer(tr, V0, V);
  Vec3d shift = Vec3d::Zero(), vel = Vec3d::Zero();
  std::size_t count = 0;
  for (std::size_t i = 0; i < tr.nodeCount(); ++i)
    if (tr.resolved[i]) {
      shift += X[i] - newMaterial[i];
      vel += V[i];
      ++count;
    }
  if (count > 0) {
    shift /= double(count);
    vel /= double(count);
  }
  for (std::size_t i = 0; i < tr.nodeCount(); ++i)
    if (!tr.resolved[i]) {
      X[i] = newMaterial[i] + shift;
      V[i] = vel;
    }
  flatten(X, x);
  flatten(V, v);
}

void createDynamicsEntities(World& world) {
  const std::vector<Entity> solids = world.owners<MaterialLevelSet>();
  for (const Entity e : solids) {
    const MaterialLevelSet& ls = world.require<MaterialLevelSet>(e);
    const SolidDynamicsDef& d = ls.def.dynamics;
    if (d.kind == SolidMotionKind::Kinematic) continue;
    SolidMesh& sm = world.require<SolidMesh>(e);
    SolidMotion m;
    const MassProperties mp = surfaceMassProperties(sm.surface.vertices, sm.surface.triangles, d.density);
    const Eigen::Quaterniond q0(Eigen::AngleAxisd(d.rotationDegrees * std::numbers::pi / 180.0, d.rotationAxis));
    if (d.kind == SolidMotionKind::Deformable) {
      // Undeformed, turned about its centre of mass c, moving with the rigid field v + omega x (x - c).
      std::vector<Vec3d> X(sm.mesh.nodeCount()), V(sm.mesh.nodeCount());
      for (std::size_t i = 0; i < X.size(); ++i) {
        X[i] = mp.centre + q0 * (sm.mesh.nodeMaterial[i].cast<double>() - mp.centre);
        V[i] = d.velocity + d.angularVelocity.cross(X[i] - mp.centre);
      }
      flatten(X, m.x);
      flatten(V, m.v);
      m.rotation.assign(4 * sm.mesh.tetCount(), 0.0);
      for (std::size_t t = 0; t < sm.mesh.tetCount(); ++t) m.rotation[4 * t] = 1.0;
      placeSolid(sm, X, V);
    } else {
      const Vec3d& c = mp.centre;
      m.rigid = {c.x(), c.y(), c.z(), q0.w(), q0.x(), q0.y(), q0.z(), d.velocity.x(), d.velocity.y(), d.velocity.z(),
                 d.angularVelocity.x(), d.angularVelocity.y(), d.angularVelocity.z(), c.x(), c.y(), c.z()};
      placeRigid(sm, m.rigid);
    }
    world.add(e, std::move(m));
  }
  const std::vector<Entity> shells = world.owners<ShellLevelSet>();
  for (const Entity e : shells) {
    const ShellLevelSet& ls = world.require<ShellLevelSet>(e);
    if (!ls.def.cloth) continue;
    SolidShell& sh = world.require<SolidShell>(e);
    ShellMotion m;
    std::vector<Vec3d> X(sh.mesh.nodeCount());
    for (std::size_t i = 0; i < X.size(); ++i) X[i] = shellPointInWorld(ls.def, sh.mesh.nodeMaterial[i]);
    flatten(X, m.x);
    m.v.assign(m.x.size(), 0.0);
    m.nodeKeys.resize(sh.mesh.nodeCount());
    for (std::size_t i = 0; i < sh.mesh.nodeCount(); ++i) m.nodeKeys[i] = std::int64_t(latticeKey(sh.mesh.nodeLattice[i]));
    sh.nodeWorld.resize(X.size());
    sh.velocity.assign(X.size(), Vec3f::Zero());
    for (std::size_t i = 0; i < X.size(); ++i) sh.nodeWorld[i] = X[i].cast<float>();
    world.add(e, std::move(m));
  }
}

void registerDynamicsSystems(Schedule& schedule, const SceneDef& scene) {
  std::vector<KinematicObject> objects = kinematicObjects(scene);
  // Where the solids bound the fluid, the fluid's walls bound the solids: a body that sinks to the floor
  // of its tank rests there instead of leaving the domain (the fluid would then lose its boundary).
  if (solidsBoundFluid(scene))
    for (KinematicObject& o : domainWallObjects(scene.fluid)) objects.push_back(std::move(o));
  const Vec3d gravity = scene.fluid.gravity;
  bool solids = false, cloth = false;
  for (const SolidDef& s : scene.solids) solids = solids || s.dynamics.kind != SolidMotionKind::Kinematic;
  for (const ShellDef& s : scene.shells) cloth = cloth || bool(s.cloth);
  if (solids) {
    SystemDesc d;
    d.name = "solid_dynamics";
    d.access.read<MaterialLevelSet>().write<SolidMotion>().write<SolidMesh>();
    if (resolvedCoupling(scene) == CouplingKind::TwoWay) d.access.write<CouplingForces>();
    auto buf = std::make_shared<DynamicsBuffers>();
    d.run = [buf, objects, gravity](World& w, const StepContext& ctx) {
      const std::vector<Entity>& owners = w.owners<SolidMotion>();
      while (buf->fem.size() < owners.size()) buf->fem.push_back(std::make_unique<FemCache>());
      std::vector<Entity> rigid;
      for (std::size_t i = 0; i < owners.size(); ++i) {
        const SolidMotionKind k = w.require<MaterialLevelSet>(owners[i]).def.dynamics.kind;
        if (k == SolidMotionKind::Deformable) stepDeformable(w, owners[i], *buf->fem[i], objects, gravity, ctx);
        else if (k == SolidMotionKind::Rigid) rigid.push_back(owners[i]);
      }
      buf->rigid.resize(rigid.size());
      if (!rigid.empty()) stepRigid(w, rigid, *buf, objects, gravity, ctx);
    };
    schedule.add(std::move(d));
  }
  if (cloth) {
    SystemDesc d;
    d.name = "cloth_dynamics";
    d.access.read<ShellLevelSet>().write<ShellMotion>().write<SolidShell>();
    if (resolvedCoupling(scene) == CouplingKind::TwoWay) d.access.write<CouplingForces>();
    auto caches = std::make_shared<std::vector<std::unique_ptr<ClothCache>>>();
    d.run = [caches, objects, gravity](World& w, const StepContext& ctx) {
      const std::vector<Entity>& owners = w.owners<ShellMotion>();
      while (caches->size() < owners.size()) caches->push_back(std::make_unique<ClothCache>());
      for (std::size_t i = 0; i < owners.size(); ++i) stepShell(w, owners[i], *(*caches)[i], objects, gravity, ctx);
    };
    schedule.add(std::move(d));
  }
}

}  // namespace mb
