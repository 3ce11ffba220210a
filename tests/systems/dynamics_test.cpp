// Solid dynamics through the engine (issue 5): the shipped scenes of a bouncing elastic torus, a sheet
// pinned at its corners, cloth draped over a sphere, a stack of ice cubes on a table and a cube sliding
// down a tilted plane, plus melting bodies that keep their motion through remeshes, determinism and resume.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <numbers>
#include <string>

#include "components/shell.h"
#include "components/solid_mesh.h"
#include "components/solid_motion.h"
#include "engine/core/simulation.h"
#include "engine/scene/scene_json.h"
#include "tests/support/determinism.h"
#include "tests/support/self_intersections.h"

namespace mb {
namespace {

SceneDef scene(const char* name) { return loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/" + name + ".json"); }

// A solid or shell by name.
Entity entity(World& w, const std::string& name) {
  for (const Entity e : w.owners<SolidMesh>())
    if (w.name(e) == name) return e;
  for (const Entity e : w.owners<SolidShell>())
    if (w.name(e) == name) return e;
  ADD_FAILURE() << "no entity " << name;
  return Entity{};
}

Vec3d nodeMean(const std::vector<double>& a) {
  Vec3d s = Vec3d::Zero();
  for (std::size_t i = 0; i < a.size(); i += 3) s += Vec3d(a[i], a[i + 1], a[i + 2]);
  return s / double(a.size() / 3);
}

double lowestSurfacePoint(const SolidMesh& sm) {
  double m = 1e30;
  for (const Vec3f& p : sm.surfaceWorld) m = std::min(m, double(p.y()));
  return m;
}

// Angular velocity of a node cloud about its mean, least squares for a rigid motion: sum r x (v - v_mean)
// = I omega with I the (unit-mass) inertia tensor.
Vec3d meanAngularVelocity(const SolidMotion& m) {
  const Vec3d c = nodeMean(m.x), vc = nodeMean(m.v);
  Vec3d L = Vec3d::Zero();
  Eigen::Matrix3d I = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < m.x.size(); i += 3) {
    const Vec3d r = Vec3d(m.x[i], m.x[i + 1], m.x[i + 2]) - c;
    L += r.cross(Vec3d(m.v[i], m.v[i + 1], m.v[i + 2]) - vc);
    I += r.squaredNorm() * Eigen::Matrix3d::Identity() - r * r.transpose();
  }
  return I.ldlt().solve(L);
}

// The paper's elastic tori (section V): dropped with a sideways speed it lands on its rim, bounces lower
// than it fell (damping, inelastic contact) and rolls: ground friction turns it (omega_z < 0 for +x
// motion). Contact is on the embedded surface, so the surface, not the mesh, rests on the ground.
TEST(Dynamics, ElasticTorusBouncesLowerThanItFellAndRollsOnItsSurface) {
  SceneDef s = scene("elastic_torus");
  s.solids[0].latticeSpacing = 0.05;  // ~10K tetrahedra
  s.frames = 30;
  Simulation sim(s);
  World& w = sim.world();
  const Entity torus = entity(w, "torus");
  const SolidMesh& sm = w.require<SolidMesh>(torus);
  const SolidMotion& m = w.require<SolidMotion>(torus);
  const double h0 = nodeMean(m.x).y(), rest = s.solids[0].shape.radius + s.solids[0].shape.minorRadius;
  double lowest = 1e30, apexAfterBounce = -1e30, lowestCentre = 1e30, spin = 0;
  bool landed = false, rising = false;
  double prevY = h0;
  while (sim.frame() < s.frames) {
    sim.stepFrame();
    lowest = std::min(lowest, lowestSurfacePoint(sm));
    const double y = nodeMean(m.x).y();
    lowestCentre = std::min(lowestCentre, y);
    if (lowestSurfacePoint(sm) < 1e-3) landed = true;
    if (landed && y > prevY) rising = true;
    if (rising) apexAfterBounce = std::max(apexAfterBounce, y);
    prevY = y;
    spin = std::min(spin, meanAngularVelocity(m).z());
  }
  std::printf("torus: dropped from centre height %.3f m (rest %.3f), lowest centre %.3f, apex after the bounce %.3f, "
              "lowest surface point %+.2e m, fastest omega_z %.2f rad/s, centre moved %.3f m in x\n",
              h0, rest, lowestCentre, apexAfterBounce, lowest, spin, nodeMean(m.x).x());
  EXPECT_TRUE(rising) << "the torus never bounced";
  EXPECT_LT(apexAfterBounce, h0 - 0.05);        // bounces lower than it fell
  EXPECT_GT(lowest, -2e-3);                     // the surface stays on the ground (finest unit 6 mm)
  // Friction made it roll forward: rolling without slipping at 1.5 m/s on its 0.21 m rim is 7 rad/s.
  EXPECT_LT(spin, -3.0);
  EXPECT_GT(nodeMean(m.x).x(), 0.5);
}

double centreHeight(const ShellMotion& m, const SolidShell& sh) {
  // The node nearest the sheet's material centre.
  std::size_t best = 0;
  for (std::size_t i = 0; i < sh.mesh.nodeCount(); ++i)
    if (sh.mesh.nodeMaterial[i].squaredNorm() < sh.mesh.nodeMaterial[best].squaredNorm()) best = i;
  return m.x[3 * best + 1];
}

double sagAtRest(double spacing, double* corner, double* speed) {
  SceneDef s = scene("pinned_sheet");
  s.shells[0].latticeSpacing = spacing;
  s.frames = 72;  // 3 s: the damped sheet has come to rest
  Simulation sim(s);
  World& w = sim.world();
  const Entity e = entity(w, "sheet");
  const ShellMotion& m = w.require<ShellMotion>(e);
  const SolidShell& sh = w.require<SolidShell>(e);
  const std::vector<double> x0 = m.x;
  while (sim.frame() < s.frames) sim.stepFrame();
  *corner = 0;
  *speed = 0;
  for (std::size_t i = 0; i < m.x.size(); i += 3) {
    *speed = std::max(*speed, Vec3d(m.v[i], m.v[i + 1], m.v[i + 2]).norm());
    const Vec2f q = sh.mesh.nodeMaterial[i / 3];
    if (std::abs(std::abs(q.x()) - 0.4f) < 1e-4f && std::abs(std::abs(q.y()) - 0.4f) < 1e-4f)
      *corner = std::max(*corner, (Vec3d(m.x[i], m.x[i + 1], m.x[i + 2]) - Vec3d(x0[i], x0[i + 1], x0[i + 2])).norm());
  }
  return s.shells[0].center.y() - centreHeight(m, sh);
}

// The sheet hanging from its four corners (the burning sheet of the paper's Fig. 12 hangs so): the
// corners stay put, the sheet sags, comes to rest, and the sag converges as the lattice is refined: on
// three lattices the change from one to the next shrinks (as the cloth test of tests/dynamics does).
// Measured: 6.32 / 6.79 / 7.10 cm, changes 0.47 then 0.31 cm (ratio 0.65; from 0.2 m to 0.1 m the change
// is only 0.17 cm, so the coarsest lattices are not yet in the asymptotic range). That is slower than the
// cloth test (ratio under 0.6, last change 2% of the sag), which holds each corner over a fixed square:
// the scene pins four single points, and a membrane held at points has no finite continuum sag (the
// displacement near a point support grows like log(1 / h)). The bounds are therefore the measured figures
// (0.7, 5%): they claim that the changes shrink on these lattices, not a rate.
TEST(Dynamics, SheetPinnedAtItsCornersSagsToARestThatConvergesWithTheLattice) {
  const double spacing[3] = {0.1, 0.05, 0.025};
  double sag[3], corner[3], speed[3];
  for (int k = 0; k < 3; ++k) sag[k] = sagAtRest(spacing[k], &corner[k], &speed[k]);
  const double d1 = std::abs(sag[1] - sag[0]), d2 = std::abs(sag[2] - sag[1]);
  std::printf("pinned sheet: sag %.4f / %.4f / %.4f m (lattice %.2f / %.2f / %.2f m): changes %.4f then %.4f m (ratio "
              "%.2f); corners moved %.1e m; largest speed at rest %.2e m/s\n", sag[0], sag[1], sag[2], spacing[0],
              spacing[1], spacing[2], d1, d2, d2 / d1, std::max({corner[0], corner[1], corner[2]}),
              std::max({speed[0], speed[1], speed[2]}));
  EXPECT_GT(sag[2], 0.01);
  EXPECT_LT(d2, 0.7 * d1);
  EXPECT_LT(d2, 0.05 * sag[2]);
  EXPECT_EQ(std::max({corner[0], corner[1], corner[2]}), 0.0);
  EXPECT_LT(std::max({speed[0], speed[1], speed[2]}), 0.02);
}

// Cloth dropped over a ball drapes around it: no node inside the ball or below the ground, and no two
// triangles of the sheet cross (Bridson, Fedkiw, Anderson 2002).
TEST(Dynamics, ClothDrapesOverASphereWithoutSelfIntersections) {
  SceneDef s = scene("cloth_drape");
  s.frames = 30;
  Simulation sim(s);
  World& w = sim.world();
  const Entity e = entity(w, "cloth");
  const ShellMotion& m = w.require<ShellMotion>(e);
  const SolidShell& sh = w.require<SolidShell>(e);
  const ShapeDef ball = s.kinematics[1].shape;
  double deepest = 1e30, lowest = 1e30;
  int crossings = 0;
  while (sim.frame() < s.frames) {
    sim.stepFrame();
    std::vector<Vec3d> x(m.x.size() / 3);
    for (std::size_t i = 0; i < x.size(); ++i) {
      x[i] = Vec3d(m.x[3 * i], m.x[3 * i + 1], m.x[3 * i + 2]);
      deepest = std::min(deepest, signedDistance(ball, x[i]));
      lowest = std::min(lowest, x[i].y());
    }
    std::vector<std::array<int, 3>> tris(sh.mesh.tris.begin(), sh.mesh.tris.end());
    crossings = std::max(crossings, test::selfIntersections(x, tris));
  }
  const double top = centreHeight(m, sh);
  std::printf("drape: centre node at %.4f m (ball top %.4f), deepest node %+.2e m from the ball, lowest %.4f m, "
              "%d crossing triangle pairs at worst\n", top, ball.center.y() + ball.radius, deepest, lowest, crossings);
  EXPECT_EQ(crossings, 0);
  EXPECT_GT(deepest, -1e-3);
  EXPECT_GT(lowest, -1e-3);
  EXPECT_NEAR(top, ball.center.y() + ball.radius, 0.02);  // it rests on the top of the ball
}

Vec3d rigidCentre(World& w, const char* name) {
  const SolidMotion& m = w.require<SolidMotion>(entity(w, name));
  return Vec3d(m.rigid[0], m.rigid[1], m.rigid[2]);
}

// Three ice cubes stacked (slightly off-centre) on a table (an OBJ mesh) settle and stay: after the first 0.25 s no
// cube moves by more than 0.1 mm (Guendelman, Bridson, Fedkiw 2003: contact with shock propagation).
TEST(Dynamics, AStackOfIceCubesRestsOnTheTable) {
  SceneDef s = scene("ice_stack");
  Simulation sim(s);
  World& w = sim.world();
  while (sim.time() < 0.25 - 1e-9) sim.stepFrame();
  const char* names[] = {"cube0", "cube1", "cube2"};
  Vec3d settled[3];
  for (int c = 0; c < 3; ++c) settled[c] = rigidCentre(w, names[c]);
  while (sim.frame() < s.frames) sim.stepFrame();
  double drift = 0, speed = 0;
  for (int c = 0; c < 3; ++c) {
    drift = std::max(drift, (rigidCentre(w, names[c]) - settled[c]).norm());
    const SolidMotion& m = w.require<SolidMotion>(entity(w, names[c]));
    speed = std::max(speed, Vec3d(m.rigid[7], m.rigid[8], m.rigid[9]).norm());
  }
  const double tableTop = s.kinematics[0].shape.mesh->hi.y();  // scenes/meshes/table.obj
  std::printf("ice stack: drift %.2e m over %.2f s, speed %.2e m/s, bottom cube %.5f m above the table\n", drift,
              sim.time() - 0.25, speed, rigidCentre(w, "cube0").y() - 0.025 - tableTop);
  EXPECT_LT(drift, 1e-4);
  EXPECT_LT(speed, 1e-3);
  EXPECT_NEAR(rigidCentre(w, "cube0").y(), tableTop + 0.025, 2e-3);
  EXPECT_NEAR(rigidCentre(w, "cube2").y(), tableTop + 0.125, 4e-3);
}

// A cube on a 30 degree plane with friction 0.3 accelerates at g (sin 30 - 0.3 cos 30) = 2.356 m/s^2.
TEST(Dynamics, ACubeSlidesDownATiltedPlaneAtTheAnalyticFrictionDeceleration) {
  SceneDef s = scene("tilted_slide");
  Simulation sim(s);
  World& w = sim.world();
  const Vec3d down(-std::cos(std::numbers::pi / 6), -std::sin(std::numbers::pi / 6), 0.0);
  auto speed = [&] {
    const SolidMotion& m = w.require<SolidMotion>(entity(w, "cube"));
    return Vec3d(m.rigid[7], m.rigid[8], m.rigid[9]).dot(down);
  };
  while (sim.time() < 0.25 - 1e-9) sim.stepFrame();
  const double t0 = sim.time(), v0 = speed();
  while (sim.frame() < s.frames) sim.stepFrame();
  const double a = (speed() - v0) / (sim.time() - t0);
  const double expected = 9.81 * (0.5 - 0.3 * std::cos(std::numbers::pi / 6));
  std::printf("tilted plane: a = %.4f m/s^2, analytic %.4f\n", a, expected);
  EXPECT_NEAR(a, expected, 0.01 * expected);
}

// Melting while moving: an ice cube melting on the table keeps resting on it as its mass properties
// shrink with the embedded surface; an elastic torus melting in free fall keeps falling at g through the
// remeshes (positions and velocities carried to new nodes by the node transfer).
TEST(Dynamics, MeltingBodiesKeepTheirMotionThroughRemeshes) {
  {
    SceneDef s = scene("ice_stack");
    s.solids.resize(1);
    s.solids[0].meltRate = 0.01;  // 1 cm/s: the 5 cm cube loses a quarter of its width per side in 0.6 s
    s.frames = 15;
    Simulation sim(s);
    World& w = sim.world();
    const SolidMesh& sm = w.require<SolidMesh>(entity(w, "cube0"));
    const double v0 = sm.volume;
    const double tableTop = s.kinematics[0].shape.mesh->hi.y();
    double worst = 0;
    while (sim.frame() < s.frames) {
      sim.stepFrame();
      worst = std::max(worst, std::abs(lowestSurfacePoint(sm) - tableTop));
    }
    const double side = 0.05 - 2 * 0.01 * sim.time();
    std::printf("melting cube: volume %.3e -> %.3e m^3 (a cube of side %.4f: %.3e); bottom within %.1e m of the table\n",
                v0, sm.volume, side, side * side * side, worst);
    EXPECT_NEAR(sm.volume, side * side * side, 0.1 * side * side * side);
    EXPECT_LT(worst, 2e-3);
  }
  {
    SceneDef s = scene("elastic_torus");
    s.kinematics.clear();
    s.fluid.boundary[int(Side::YMin)] = BoundaryKind::Open;
    s.solids[0].latticeSpacing = 0.06;
    s.solids[0].meltRate = 0.02;
    s.solids[0].dynamics.velocity = Vec3d::Zero();
    s.frames = 6;
    Simulation sim(s);
    World& w = sim.world();
    const Entity e = entity(w, "torus");
    const SolidMotion& m = w.require<SolidMotion>(e);
    const std::uint64_t version0 = w.require<SolidMesh>(e).version;
    while (sim.frame() < s.frames) sim.stepFrame();
    const double vy = nodeMean(m.v).y();
    std::printf("melting torus in free fall: %llu remeshes, mean node velocity %.4f m/s after %.3f s (g t = %.4f)\n",
                static_cast<unsigned long long>(w.require<SolidMesh>(e).version - version0), vy, sim.time(), -9.81 * sim.time());
    EXPECT_GT(w.require<SolidMesh>(e).version, version0 + 10);
    EXPECT_NEAR(vy, -9.81 * sim.time(), 0.01 * 9.81 * sim.time());
  }
}

// Issue 12, "smooth mass change": a melting body's nodal masses follow its embedded volume, floored, and
// a remesh carries every persisting node's state over, so a remesh must not kick the body. The largest
// velocity change of a persisting node (same id) over the substeps in which the mesh was rebuilt, less
// what gravity gave it, for a flat elastic torus melting in free fall (no other force: the remesh alone)
// and melting while it rests on the ground (contact and elasticity load the nodes whose masses change),
// the latter beside the same torus resting without melting. Returns {remesh substeps, largest change}.
struct RemeshKick {
  int remeshes = 0;
  double worst = 0;       ///< m/s, over the remeshing substeps after `settle`
  double worstOther = 0;  ///< m/s, over the other substeps after `settle`
  double dt = 0;          ///< the substep of the worst change
};
RemeshKick remeshKick(bool ground, double meltRate) {
  SceneDef s = scene("elastic_torus");
  if (!ground) {
    s.kinematics.clear();
    s.fluid.boundary[int(Side::YMin)] = BoundaryKind::Open;  // the domain's floor is a wall the solid would land on
  }
  SolidDef& d = s.solids[0];
  d.shape.axis = Vec3d(0, 1, 0);
  d.shape.center = Vec3d(0.0, d.shape.minorRadius + 0.002, 0.0);
  d.dynamics.velocity = Vec3d::Zero();
  d.meltRate = meltRate;
  s.frames = 24;
  Simulation sim(s);
  World& w = sim.world();
  const SolidMesh& sm = w.require<SolidMesh>(entity(w, "torus"));
  const Vec3d g = s.fluid.gravity;
  std::map<std::int64_t, Vec3f> before;
  auto remember = [&] {
    before.clear();
    for (std::size_t i = 0; i < sm.nodeId.size(); ++i) before[sm.nodeId[i]] = sm.velocity[i];
  };
  remember();
  std::uint64_t version = sm.version;
  RemeshKick k;
  sim.onSubstep([&](const SubstepInfo& info) {
    double worst = 0;
    for (std::size_t i = 0; i < sm.nodeId.size(); ++i) {
      const auto it = before.find(sm.nodeId[i]);
      if (it == before.end()) continue;
      worst = std::max(worst, (sm.velocity[i].cast<double>() - it->second.cast<double>() - info.dt * g).norm());
    }
    // On the ground the first half second settles the torus; its landing is not a remesh's kick.
    if (!ground || info.time > 0.5) {
      if (sm.version != version) {
        ++k.remeshes;
        if (worst > k.worst) { k.worst = worst; k.dt = info.dt; }
      } else {
        k.worstOther = std::max(k.worstOther, worst);
      }
    }
    version = sm.version;
    remember();
    return true;
  });
  while (sim.frame() < s.frames) sim.stepFrame();
  return k;
}

TEST(Dynamics, ARemeshChangesNoNodeVelocityByMoreThanGravityInASubstep) {
  const RemeshKick fall = remeshKick(false, 0.02), melt = remeshKick(true, 0.02), rest = remeshKick(true, 0.0);
  std::printf("[remesh] free fall: %d remeshing substeps, largest node velocity change beyond g dt %.3e m/s "
              "(g dt = %.3e)\n", fall.remeshes, fall.worst, 9.81 * fall.dt);
  std::printf("[remesh] on the ground after 0.5 s: melting %d remeshing substeps, largest %.3e m/s (g dt = %.3e); "
              "the same torus not melting, largest %.3e m/s\n", melt.remeshes, melt.worst, 9.81 * melt.dt, rest.worstOther);
  ASSERT_GT(fall.remeshes, 10);
  ASSERT_GT(melt.remeshes, 10);
  // The remesh itself carries the motion over: in free fall no persisting node changes by more than a
  // thousandth of what gravity gives it in a substep.
  EXPECT_LT(fall.worst, 1e-3 * 9.81 * fall.dt);
  // Under load the criterion of the issue (below g dt) is not met, and not by the remesh alone: the torus
  // resting without melting already jitters by several g dt in its contact. Kept visible, bounded at
  // twice that jitter so that a pop on top of it fails.
  EXPECT_LT(melt.worst, 2.0 * rest.worstOther);
}

// A scene with a deformable torus, rigid cubes and cloth: the same state hash at 1 and 2 threads, and
// after a save and a load into a fresh simulation.
// A rigid cube that melts away entirely leaves the step: the bake goes on past it (it stopped with
// "surfaceMassProperties: enclosed volume not positive" in the Fig. 8 scene), the other cubes keep resting
// on the table, and the gone one holds its last state.
TEST(Dynamics, ARigidSolidThatMeltsAwayLeavesTheStep) {
  SceneDef s = scene("ice_stack");
  s.solids[2].meltRate = 0.05;  // the 5 cm top cube is gone in 0.5 s
  s.frames = 18;
  Simulation sim(s);
  World& w = sim.world();
  const SolidMesh& top = w.require<SolidMesh>(entity(w, "cube2"));
  const SolidMesh& bottom = w.require<SolidMesh>(entity(w, "cube0"));
  const double tableTop = s.kinematics[0].shape.mesh->hi.y();
  while (sim.frame() < s.frames) sim.stepFrame();
  std::printf("melted cube: volume %.3e m^3 after %.2f s; bottom cube %.4f m above the table\n", top.volume, sim.time(),
              lowestSurfacePoint(bottom) - tableTop);
  EXPECT_LT(top.volume, 1e-12);
  EXPECT_LT(std::abs(lowestSurfacePoint(bottom) - tableTop), 2e-3);
}

// The fluid domain's walls bound the solids that bound the fluid: an ice cube with no table or floor object
// lands on the domain's floor and rests there; one thrown sideways hits the x+ wall without passing it and
// comes to rest on the floor inside; with the floor open it falls out of the domain, as every solid did
// before the walls were collision objects (Fig. 13's cubes left through the floor).
TEST(Dynamics, TheFluidDomainsWallsAreWallsForTheSolids) {
  SceneDef s = scene("ice_stack");
  s.kinematics.clear();
  s.solids.resize(1);  // cube0, 5 cm, its centre 0.426 m above the domain's floor at y = 0
  s.frames = 24;
  const double half = 0.025, wallX = s.fluid.origin.x() + s.fluid.size.x();
  struct Result { Vec3d x, v; double furthestX = -1e30, lowestY = 1e30; };
  const auto run = [](const SceneDef& scene) {
    Simulation sim(scene);
    const SolidMesh& sm = sim.world().require<SolidMesh>(entity(sim.world(), "cube0"));
    Result r;
    sim.onSubstep([&](const SubstepInfo&) {
      for (const Vec3f& p : sm.surfaceWorld) {
        r.furthestX = std::max(r.furthestX, double(p.x()));
        r.lowestY = std::min(r.lowestY, double(p.y()));
      }
      return true;
    });
    while (sim.frame() < scene.frames) sim.stepFrame();
    const SolidMotion& m = sim.world().require<SolidMotion>(entity(sim.world(), "cube0"));
    r.x = Vec3d(m.rigid[0], m.rigid[1], m.rigid[2]);
    r.v = Vec3d(m.rigid[7], m.rigid[8], m.rigid[9]);
    return r;
  };
  const Result rest = run(s);
  SceneDef thrown = s;
  thrown.solids[0].dynamics.velocity = Vec3d(2.0, 0.0, 0.0);  // 0.58 m sideways before it lands: the wall is 0.5 m away
  const Result wall = run(thrown);
  SceneDef open = s;
  open.fluid.boundary[int(Side::YMin)] = BoundaryKind::Open;
  const Result fallen = run(open);
  std::printf("domain walls after 1 s: dropped cube centre %.4f m above the floor (half side %.3f), speed %.1e m/s, "
              "lowest surface point %.1e m; thrown cube: furthest surface point %.1e m from the x+ wall, rests %.3f m "
              "from it at y = %.4f; floor open: centre at y = %.3f m\n",
              rest.x.y(), half, rest.v.norm(), rest.lowestY, wallX - wall.furthestX, wallX - wall.x.x(), wall.x.y(), fallen.x.y());
  EXPECT_NEAR(rest.x.y(), half, 2e-3);
  EXPECT_LT(rest.v.norm(), 1e-2);
  EXPECT_GT(rest.lowestY, -2e-3);
  EXPECT_GT(wallX - wall.furthestX, -2e-3);  // never more than 2 mm into the wall
  EXPECT_NEAR(wall.x.y(), half, 2e-3);
  EXPECT_LT(wall.v.norm(), 1e-2);
  EXPECT_LT(fallen.x.y(), -3.0);  // free fall from 0.426 m for 1 s: 0.426 - 4.9
}

// A moving solid or shell that starts beyond a wall would meet it as one deep contact: the scene is refused,
// naming the solid and the side, before anything runs. Open sides and scenes whose solids do not bound the
// fluid (coupling "none") take no walls and are not checked.
TEST(Dynamics, ASolidStartingBeyondADomainWallIsRefusedNamingIt) {
  SceneDef s = scene("ice_stack");
  s.solids[1].shape.center.x() = 0.49;  // 5 cm wide: 2 cm beyond the x+ wall at 0.5
  try {
    Simulation sim(s);
    ADD_FAILURE() << "the scene was accepted";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.path, "/solids/1");
    EXPECT_NE(std::string(e.what()).find("x+ wall"), std::string::npos) << e.what();
  }
  SceneDef open = s;
  open.fluid.boundary[int(Side::XMax)] = BoundaryKind::Open;
  EXPECT_NO_THROW(Simulation{open});
  SceneDef uncoupled = s;
  uncoupled.coupling = CouplingKind::None;
  EXPECT_NO_THROW(Simulation{uncoupled});
}

TEST(Dynamics, SameHashAtOneAndTwoThreadsAndAfterAResume) {
  SceneDef s = scene("ice_stack");
  const SceneDef torus = scene("elastic_torus"), cloth = scene("cloth_drape");
  s.solids.push_back(torus.solids[0]);
  s.solids.back().latticeSpacing = 0.06;
  s.solids.back().meltRate = 0.01;
  s.solids.back().shape.center = Vec3d(0.0, 1.0, 0.0);
  s.kinematics.push_back(torus.kinematics[0]);
  s.shells.push_back(cloth.shells[0]);
  s.shells.back().latticeSpacing = 0.1;
  s.shells.back().center = Vec3d(0, 0.55, 0);
  s.fluid.origin = cloth.fluid.origin;  // the sheet is wider than the ice stack's domain, whose walls it would start beyond
  s.fluid.size = cloth.fluid.size;
  s.frames = 6;
  test::expectSameHashAtOneAndTwoThreadsAndAfterAResume(s, 3);
}

}  // namespace
}  // namespace mb
