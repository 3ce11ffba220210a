// The paper's single torus (Fig. 7): a kinematic torus melting at a constant rate, its level set
// evolved in material space on the lattice points and its boundary extracted by marching tetrahedra.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <numbers>

#include "components/material_level_set.h"
#include "components/solid_mesh.h"
#include "engine/core/simulation.h"
#include "engine/mesh/material_grid.h"
#include "engine/scene/scene_json.h"

namespace mb {
namespace {

TEST(Melting, TorusVolumeFollowsConstantRateMelting) {
  SceneDef s = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/melting_torus.json");
  s.fps = 10;
  s.fluid.resolution = 8;
  const SolidDef& def = s.solids.at(0);
  const double R = def.shape.radius, r = def.shape.minorRadius, rate = def.meltRate;
  Simulation sim(s);
  auto exact = [&](double t) { return 2 * std::numbers::pi * std::numbers::pi * R * (r - rate * t) * (r - rate * t); };
  const SolidMesh& sm = sim.world().all<SolidMesh>().at(0);
  EXPECT_NEAR(sm.volume / exact(0), 1.0, 0.005) << "initial volume";
  std::size_t firstNodes = sm.mesh.nodeCount();
  // Until the tube is 40% of its radius: the error of the embedded surface grows as (h / r)^2.
  while (r - rate * sim.time() > 0.4 * r + 1e-9) {
    const FrameReport rep = sim.stepFrame();
    ASSERT_EQ(rep.solids.size(), 1u);
    const double v = rep.solids[0].volume, e = exact(rep.time);
    std::printf("t = %.2f s: volume %.6f m^3, exact %.6f (rel %+.4f), %zu nodes, %zu tets\n", rep.time, v, e,
                v / e - 1, rep.solids[0].nodes, rep.solids[0].elements);
    EXPECT_NEAR(v / e, 1.0, 0.01) << "t = " << rep.time;
  }
  // The mesh follows the boundary: a thinner tube needs fewer nodes.
  EXPECT_LT(sm.mesh.nodeCount(), firstNodes);
}

TEST(Melting, MeshNodesAreLatticePointsAndPhiIsCopiedExactly) {
  SceneDef s = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/melting_torus.json");
  s.fluid.resolution = 8;
  Simulation sim(s);
  sim.stepFrame();
  const MaterialLevelSet& ls = sim.world().all<MaterialLevelSet>().at(0);
  const SolidMesh& sm = sim.world().all<SolidMesh>().at(0);
  ASSERT_GT(sm.mesh.nodeCount(), 1000u);
  // Background grid -> mesh: every node's phi is the grid's value at the same lattice point, bit-exact.
  for (std::size_t n = 0; n < sm.mesh.nodeCount(); ++n) {
    const Vec3i l = sm.mesh.nodeLattice[n];
    ASSERT_TRUE(ls.phi.inBox(l));
    ASSERT_EQ(sm.mesh.nodePhi[n], ls.phi.at(l)) << "node " << n;
    const Vec3d p = ls.lattice.position(l);
    ASSERT_NEAR((p - sm.mesh.nodeMaterial[n].cast<double>()).norm(), 0.0, 1e-6);
  }
  // Mesh -> background grid: a nodal field filled onto the band lands on the nodes' points unchanged.
  MaterialGridWorkspace ws;
  std::vector<float> back;
  fillBandFromMesh(ls.phi, sm.mesh, sm.mesh.nodePhi, 0.0f, back, ws);
  std::size_t onBand = 0;
  for (std::size_t n = 0; n < sm.mesh.nodeCount(); ++n) {
    const std::ptrdiff_t i = ls.phi.find(sm.mesh.nodeLattice[n]);
    if (i < 0) continue;  // deep inside: the grid holds only the sign there
    ++onBand;
    ASSERT_EQ(back[std::size_t(i)], ls.phi.values[std::size_t(i)]) << "node " << n;
  }
  EXPECT_GT(onBand, sm.mesh.nodeCount() / 2);
  // The band is sparse. At this coarse resolution the band (h0 + 4 units each side of the surface,
  // in 8^3 tiles) is as thick as the tube's radius, so it saves 40%; the saving grows with resolution
  // (tests/mesh/material_grid_test.cpp, bench/mesh_bench.cpp).
  const double dense = double(ls.phi.dims.x()) * ls.phi.dims.y() * ls.phi.dims.z();
  std::printf("band %zu points in %zu tiles, dense box %.0f points\n", ls.phi.pointCount(), ls.phi.tileCount(), dense);
  EXPECT_LT(double(ls.phi.pointCount()), 0.65 * dense);
}

}  // namespace
}  // namespace mb

namespace mb {
namespace {

// Melting driven by temperature (paper section IX, Fig. 10): a flat torus whose lower part sits in a
// hot band melts from below at coefficient * (T - T_melt), while its cold top does not move.
TEST(Melting, HotBandMeltsTheBottomAndLeavesTheColdTop) {
  SceneDef s = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/melting_torus.json");
  s.fps = 10;
  s.fluid.resolution = 8;
  SolidDef& d = s.solids.at(0);
  d.refinementLevels = 1;
  d.meltRate = 0;
  d.temperature = 263.15;       // below melting: no melting outside the band
  d.meltTemperature = 273.15;
  d.meltCoefficient = 1e-3;     // 0.1 m/s at 100 K above melting
  d.hotBandHeight = 0.45;
  d.hotBandTemperature = 373.15;
  Simulation sim(s);
  const SolidMesh& sm = sim.world().all<SolidMesh>().at(0);
  auto extent = [&](int axis, bool top) {
    float m = top ? -1e9f : 1e9f;
    for (const Vec3f& p : sm.surfaceWorld) m = top ? std::max(m, p[axis]) : std::min(m, p[axis]);
    return double(m);
  };
  const double unit = sim.world().all<MaterialLevelSet>().at(0).lattice.unit();
  const double bottom0 = extent(1, false), top0 = extent(1, true);
  double volume = sm.volume;
  for (int f = 0; f < 3; ++f) {
    const FrameReport r = sim.stepFrame();
    EXPECT_LE(r.solids[0].volume, volume * (1 + 1e-9)) << "the solid only loses material";
    volume = r.solids[0].volume;
  }
  const double t = sim.time(), speed = 0.1;
  const double bottom = extent(1, false), top = extent(1, true);
  std::printf("bottom %.4f -> %.4f (expected %.4f), top %.4f -> %.4f, unit %.4f\n", bottom0, bottom,
              bottom0 + speed * t, top0, top, unit);
  EXPECT_NEAR(bottom, bottom0 + speed * t, 1.5 * unit);
  EXPECT_NEAR(top, top0, 0.5 * unit);
  // The hot region's nodes carry the band's temperature into the output.
  float hottest = 0;
  for (float T : sm.temperature) hottest = std::max(hottest, T);
  EXPECT_FLOAT_EQ(hottest, 373.15f);
}

// The band is in the world: a rigid ball dropped from 0.25 m onto the ground does not melt while it
// falls (its material lies above the band) and melts from the bottom once it lies in the band (the paper's
// Fig. 10, tori falling onto a hot surface; the band read the material position, so a falling body never
// met it).
TEST(Melting, HotBandHeatsAFallenBodyWhereItLands) {
  SceneDef s;
  s.name = "block_on_hot_plate";
  s.fps = 24;
  s.fluid.size = Vec3d(0.6, 0.6, 0.6);
  s.fluid.origin = Vec3d(-0.3, 0.0, -0.3);
  s.fluid.resolution = 12;
  s.coupling = CouplingKind::None;
  KinematicDef ground;
  ground.name = "ground";
  ground.shape.kind = ShapeKind::Plane;
  ground.shape.center = Vec3d::Zero();
  ground.shape.axis = Vec3d::UnitY();
  s.kinematics.push_back(ground);
  SolidDef d;
  d.name = "block";
  d.shape.kind = ShapeKind::Sphere;  // a box's corners round off in the level set's reinitialization
  d.shape.center = Vec3d(0, 0.3, 0);
  d.shape.radius = 0.05;
  d.latticeSpacing = 0.04;
  d.refinementLevels = 1;
  d.temperature = 293.15;
  d.meltTemperature = 303.15;
  d.meltCoefficient = 1e-3;  // 7 cm/s in the band
  d.meltIntoLiquid = false;
  d.hotBandHeight = 0.02;
  d.hotBandTemperature = 373.15;
  d.dynamics.kind = SolidMotionKind::Rigid;
  d.dynamics.density = 900;
  d.dynamics.restitution = 0.0;
  s.solids.push_back(d);
  Simulation sim(s);
  const double v0 = sim.world().all<SolidMesh>().at(0).volume;
  FrameReport r;
  while (sim.time() < 0.15) r = sim.stepFrame();  // still falling: 0.11 m in 0.15 s
  // (0.15% of its volume goes to the reinitialization of a ball 2.5 lattice cells across)
  EXPECT_NEAR(r.solids[0].volume, v0, 5e-3 * v0) << "no melting in the air";
  while (sim.frame() < 24) r = sim.stepFrame();
  std::printf("[hot band] ball %.3e m^3 -> %.3e m^3 after %.2f s on the plate\n", v0, r.solids[0].volume, sim.time());
  EXPECT_LT(r.solids[0].volume, 0.9 * v0);
}

}  // namespace
}  // namespace mb

namespace mb {
namespace {

// CSG union with a fixed shape (paper section IX): the part of the torus inside the kept box never
// melts, so once the rest is gone exactly half the torus is left.
TEST(Melting, KeptRegionDoesNotMelt) {
  SceneDef s = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/melting_torus.json");
  s.fps = 2;
  s.frames = 3;
  s.fluid.resolution = 8;
  SolidDef& d = s.solids.at(0);
  d.refinementLevels = 1;
  d.meltRate = 0.1;  // the tube (r = 0.1) is gone after 1 s
  ShapeDef half;
  half.kind = ShapeKind::Box;
  half.center = Vec3d(1.0, 0.5, 0.5);   // x > 0.5: half of the ring
  half.halfExtents = Vec3d(0.5, 0.5, 0.5);
  d.keep = half;
  Simulation sim(s);
  FrameReport r;
  for (int f = 0; f < 3; ++f) r = sim.stepFrame();
  const double R = d.shape.radius, rr = d.shape.minorRadius;
  const double halfTorus = std::numbers::pi * std::numbers::pi * R * rr * rr;
  std::printf("volume left %.6f, half torus %.6f\n", r.solids[0].volume, halfTorus);
  EXPECT_NEAR(r.solids[0].volume / halfTorus, 1.0, 0.01);
}

}  // namespace
}  // namespace mb

namespace mb {
namespace {

// A box melting from nodal temperatures that grow linearly in x (paper sections IV and IX: the nodal
// temperature reaches the background grid through the mesh, and the front moves at
// coefficient * (T - T_melt)): the top face sinks faster where it is hotter, at the local speed.
TEST(Melting, NodalTemperatureGradientMovesTheFrontAtTheLocalSpeed) {
  SceneDef s = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/melting_torus.json");
  s.fps = 10;
  s.fluid.resolution = 8;
  SolidDef& d = s.solids.at(0);
  d.shape = ShapeDef{};
  d.shape.kind = ShapeKind::Box;
  d.shape.center = Vec3d(0.5, 0.5, 0.5);
  d.shape.halfExtents = Vec3d(0.2, 0.1, 0.2);
  d.refinementLevels = 1;
  d.meltRate = 0;
  d.meltTemperature = 273.15;
  d.meltCoefficient = 1e-3;
  const double c = d.meltCoefficient, Tm = d.meltTemperature;
  auto T = [&](double x) { return Tm + 50 + 625 * (x - 0.3); };  // 50 K to 300 K above melting
  d.temperature = T(0.5);
  Simulation sim(s);
  SolidMesh& sm = sim.world().all<SolidMesh>().at(0);
  for (std::size_t i = 0; i < sm.mesh.nodeCount(); ++i) sm.temperature[i] = float(T(sm.mesh.nodeMaterial[i].x()));
  const double unit = sim.world().all<MaterialLevelSet>().at(0).lattice.unit();
  auto topAt = [&](double x) {
    double sum = 0;
    int n = 0;
    for (const Vec3f& p : sm.surfaceWorld)
      if (std::abs(p.x() - x) < 0.5 * unit && std::abs(p.z() - 0.5) < 0.1 && p.y() > 0.55) { sum += p.y(); ++n; }
    EXPECT_GT(n, 0);
    return sum / std::max(n, 1);
  };
  const double xs[3] = {0.4, 0.475, 0.55};
  double top0[3];
  for (int q = 0; q < 3; ++q) top0[q] = topAt(xs[q]);
  for (int f = 0; f < 2; ++f) sim.stepFrame();
  // The node transfer keeps a linear field linear: survivors copy, new nodes average their parent edge.
  for (std::size_t i = 0; i < sm.mesh.nodeCount(); ++i)
    ASSERT_NEAR(sm.temperature[i], T(sm.mesh.nodeMaterial[i].x()), 1e-3) << "node " << i;
  const double t = sim.time();
  for (int q = 0; q < 3; ++q) {
    const double drop = top0[q] - topAt(xs[q]), expected = c * (T(xs[q]) - Tm) * t;
    std::printf("x = %.3f: top sank %.5f m, expected %.5f (%.2f units off)\n", xs[q], drop, expected, (drop - expected) / unit);
    EXPECT_NEAR(drop, expected, 0.3 * unit);
  }
}

// A 10 cm cube (10 lattice units across) at -10 C in air at `air` K, melting at c (T - T_melt) once its
// surface nodes, relaxing toward the air, pass its melting point (the scene of the two tests below).
SceneDef warmedCube(double air) {
  SceneDef s;
  s.name = "cube";
  s.fps = 24;
  s.fluid.size = Vec3d(0.5, 0.5, 0.5);
  s.fluid.resolution = 20;
  s.fluid.gravity = Vec3d::Zero();
  SolidDef c;
  c.name = "cube";
  c.shape.kind = ShapeKind::Box;
  c.shape.center = Vec3d(0.25, 0.25, 0.25);
  c.shape.halfExtents = Vec3d::Constant(0.05);
  c.latticeSpacing = 0.04;
  c.refinementLevels = 1;
  c.temperature = 263.15;
  c.meltCoefficient = 1e-4;
  c.heatTransferRate = 40;
  c.meltIntoLiquid = false;
  s.solids.push_back(c);
  s.fluid.ambientTemperature = air;
  return s;
}

// Warmed by 20 C air the cube melts only as far as its front speed says, the surface nodes relaxing toward
// the air by backward Euler (as solid_heat does). The reinitialisation after each step keeps the points
// within 1.5 units of the front: re-estimated from per-axis crossings they rounded the cube's edges and
// corners at its first step (-9.5% of its volume in the first frame, where the front moved 0.001 units),
// which the melt then counted as melted.
TEST(Melting, AWarmedCubeLosesOnlyWhatItsFrontSpeedMelts) {
  const SceneDef s = warmedCube(293.15);
  const SolidDef& c = s.solids[0];
  Simulation sim(s);
  const SolidMesh& sm = sim.world().all<SolidMesh>().at(0);
  const double v0 = sm.volume, a = 0.1;
  double T = c.temperature, r = 0;
  for (int f = 1; f <= 4; ++f) {
    const FrameReport rep = sim.stepFrame();
    const double dt = 1.0 / s.fps / rep.substeps;
    for (int n = 0; n < rep.substeps; ++n) {
      T = (T + c.heatTransferRate * dt * s.fluid.ambientTemperature) / (1 + c.heatTransferRate * dt);
      r += c.meltCoefficient * std::max(0.0, T - c.meltTemperature) * dt;
    }
    const double model = a * a * a - (a - 2 * r) * (a - 2 * r) * (a - 2 * r), lost = v0 - sm.volume;
    std::printf("[melting] frame %d: the cube lost %.3e m^3 (%.2f%%), the front speed's model %.3e\n", f, lost,
                100 * lost / v0, model);
    EXPECT_NEAR(lost / model, 1.0, 0.3) << "frame " << f;
  }
}

// In air below its melting point the same cube does not melt: its mesh keeps its volume exactly through its
// steps. The points a unit from a face on the lattice are kept by the reinitialisation too (within 1.5
// units): re-swept, they moved the first remesh's surface by 2.5% of the volume.
TEST(Melting, ACubeInColdAirKeepsItsVolume) {
  Simulation sim(warmedCube(263.15));
  const SolidMesh& sm = sim.world().all<SolidMesh>().at(0);
  const double v0 = sm.volume;
  for (int f = 0; f < 3; ++f) sim.stepFrame();
  std::printf("[melting] in cold air: %.6e m^3 after 3 frames, %.6e at the start\n", sm.volume, v0);
  EXPECT_NEAR(sm.volume / v0, 1.0, 1e-6);
}

// Surviving nodes keep their identity through the remeshes of a melting run; new nodes take fresh ids.
TEST(Melting, NodeIdsPersistAcrossRemeshes) {
  SceneDef s = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/melting_torus.json");
  s.fps = 10;
  s.fluid.resolution = 8;
  s.solids.at(0).refinementLevels = 1;
  Simulation sim(s);
  const SolidMesh& sm = sim.world().all<SolidMesh>().at(0);
  std::map<std::uint64_t, std::int64_t> idAt;
  for (std::size_t i = 0; i < sm.mesh.nodeCount(); ++i) idAt[latticeKey(sm.mesh.nodeLattice[i])] = sm.nodeId[i];
  std::int64_t maxId = std::int64_t(sm.mesh.nodeCount()) - 1;
  std::size_t survivors = 0, fresh = 0;
  for (int f = 0; f < 3; ++f) {
    sim.stepFrame();
    ASSERT_EQ(sm.nodeId.size(), sm.mesh.nodeCount());
    std::set<std::int64_t> unique(sm.nodeId.begin(), sm.nodeId.end());
    ASSERT_EQ(unique.size(), sm.nodeId.size()) << "ids are unique";
    std::map<std::uint64_t, std::int64_t> next;
    for (std::size_t i = 0; i < sm.mesh.nodeCount(); ++i) {
      const std::uint64_t key = latticeKey(sm.mesh.nodeLattice[i]);
      const auto it = idAt.find(key);
      if (it != idAt.end()) { ASSERT_EQ(sm.nodeId[i], it->second); ++survivors; }
      else { ASSERT_GT(sm.nodeId[i], maxId); ++fresh; }
      next[key] = sm.nodeId[i];
    }
    for (std::int64_t id : sm.nodeId) maxId = std::max(maxId, id);
    EXPECT_EQ(sm.nextNodeId.at(0), maxId + 1);
    idAt = std::move(next);
  }
  EXPECT_GT(survivors, 1000u);
  EXPECT_GT(fresh, 0u);
}

// The sparse band, its tile signs and the nodal state (temperature, ids) go through save/load: a run
// resumed from a saved state reaches the same hash as one that never stopped, for constant-rate and for
// temperature-driven melting.
TEST(Melting, ResumedSolidReachesTheSameHash) {
  for (bool hot : {false, true}) {
    SceneDef s = loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/melting_torus.json");
    s.fps = 10;
    s.fluid.resolution = 8;
    SolidDef& d = s.solids.at(0);
    d.refinementLevels = 1;
    if (hot) {
      d.meltRate = 0;
      d.temperature = 263.15;
      d.meltCoefficient = 1e-3;
      d.hotBandHeight = 0.45;
    } else {
      d.meltRate = 0.2;  // 0.4 units per substep: the band is re-swept every 5 substeps (ls.shift)
    }
    Simulation a(s);
    a.stepFrame();
    const StateArchive mid = a.saveState();
    const std::uint64_t midHash = a.stateHash();
    const std::uint64_t expected = a.stepFrame().stateHash;
    Simulation b(s);
    EXPECT_NE(b.stateHash(), midHash);
    b.loadState(mid);
    EXPECT_EQ(b.stateHash(), midHash) << (hot ? "hot band" : "constant rate");
    EXPECT_EQ(b.stepFrame().stateHash, expected) << (hot ? "hot band" : "constant rate");
    const SolidMesh& sa = a.world().all<SolidMesh>().at(0);
    const SolidMesh& sb = b.world().all<SolidMesh>().at(0);
    EXPECT_EQ(sa.nodeId, sb.nodeId);
    EXPECT_EQ(sa.volume, sb.volume);
  }
}

}  // namespace
}  // namespace mb
