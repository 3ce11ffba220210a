#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "engine/levelset/shape.h"
#include "engine/scene/scene_json.h"

namespace mb {
namespace {

const char* kMinimal = R"({"name": "t", "fluid": {"resolution": 8, "size": [1, 1, 1]},
  "sources": [{"kind": "smoke", "shape": {"type": "sphere", "center": [0.5, 0.2, 0.5], "radius": 0.2}}]})";

// Expects parseScene to refuse `text` with an error at JSON path `path`.
void expectError(const std::string& text, const std::string& path) {
  try {
    parseScene(text);
    ADD_FAILURE() << "accepted: " << text;
  } catch (const SceneError& e) {
    EXPECT_EQ(e.path, path) << e.what();
  }
}

TEST(SceneJson, DefaultsFillTheResolvedSceneAndItRoundTrips) {
  const SceneDef s = parseScene(kMinimal);
  EXPECT_EQ(s.fps, 24.0);
  EXPECT_EQ(s.fluid.shape().nx, 8);
  EXPECT_EQ(s.fluid.boundary[int(Side::YMax)], BoundaryKind::Open);
  const std::string resolved = sceneToJson(s);
  EXPECT_EQ(sceneToJson(parseScene(resolved)), resolved);
}

// Every scene under scenes/ (the paper's examples in scenes/paper/ too) loads, is named after its file and
// round-trips; each of the paper's examples comes at a preview size and at the paper's grid (NAME_paper).
TEST(SceneJson, EveryShippedSceneLoadsAndRoundTrips) {
  int count = 0, paper = 0;
  for (const auto& e : std::filesystem::recursive_directory_iterator(std::string(MELTBURN_SOURCE_DIR) + "/scenes")) {
    if (e.path().extension() != ".json") continue;
    if (e.path().parent_path().filename() == "paper" && !e.path().stem().string().ends_with("_paper")) {
      ++paper;
      std::filesystem::path big = e.path();
      big.replace_filename(e.path().stem().string() + "_paper.json");
      EXPECT_TRUE(std::filesystem::exists(big)) << big;
    }
    const SceneDef s = loadScene(e.path());
    EXPECT_EQ(s.name, e.path().stem().string());
    const std::string resolved = sceneToJson(s);
    EXPECT_EQ(sceneToJson(parseScene(resolved)), resolved) << e.path();
    ++count;
  }
  EXPECT_GE(count, 10);
  EXPECT_EQ(paper, 7) << "the paper's Figs. 1, 7, 8, 10, 12, 13 and 14";
}

// The inputs the scene fuzzer stopped on (tests/fuzz/regressions/scene/, which seed every fuzz run): 5 m long
// domains whose liquid cylinder misses the grid or reaches it only high up. The scan behind "covers no cell
// centre" took 2.2 s and 30 s on them in the fuzz build (tests/levelset/shape_test.cpp checks the block
// skipping that replaced it); here, the answers: the first is refused naming its shape, the second loads.
TEST(SceneJson, TheInputsTheFuzzerStoppedOnAreAnsweredNamingTheField) {
  const std::string dir = std::string(MELTBURN_SOURCE_DIR) + "/tests/fuzz/regressions/scene/";
  const auto read = [&](const char* name) {
    std::ifstream in(dir + name);
    return std::string(std::istreambuf_iterator<char>(in), {});
  };
  try {
    (void)parseScene(read("liquid_outside_a_long_domain.json"));
    ADD_FAILURE() << "a liquid outside the domain was accepted";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.path, "/liquid/shape");
  }
  const SceneDef reached = parseScene(read("liquid_reaching_a_long_domain_high_up.json"));
  EXPECT_EQ(reached.fluid.shape().nz, 1278);  // 254 x 254 x 1278: 82M cells
}

// Axes are normalized once: the resolved scene's unit axes parse back to the same bits (a second division
// by a norm within rounding of 1 moved the last bit of a tilted torus's axis and a rotation axis, so the
// resolved scene, which a resumed bake is rebuilt from, was not a fixed point).
TEST(SceneJson, TiltedAxesRoundTripBitForBit) {
  const SceneDef s = parseScene(R"({
    "solids": [{"name": "t", "shape": {"type": "torus", "center": [0.5, 1, 0.5], "axis": [0.3, 1, 0], "radius": 0.2,
                "minor_radius": 0.05}, "dynamics": {"kind": "rigid", "rotation_axis": [1, 0.2, 0.4], "rotation_degrees": 23}}]})");
  const std::string resolved = sceneToJson(s);
  const SceneDef r = parseScene(resolved);
  EXPECT_EQ(r.solids[0].shape.axis, s.solids[0].shape.axis);
  EXPECT_EQ(r.solids[0].dynamics.rotationAxis, s.solids[0].dynamics.rotationAxis);
  EXPECT_EQ(sceneToJson(r), resolved);
  EXPECT_NEAR(s.solids[0].shape.axis.norm(), 1.0, 1e-15);
}

// The resolved scene keeps every optional part (it is what a resumed bake is rebuilt from): the keep
// regions of solids and shells, the liquid and its prescribed velocity.
TEST(SceneJson, ResolvedSceneKeepsOptionalParts) {
  const SceneDef s = parseScene(R"({
    "liquid": {"shape": {"type": "sphere", "center": [0.5, 0.5, 0.5], "radius": 0.2}, "particles_per_cell": 16,
               "velocity": {"flow": "deformation", "period": 3}},
    "shells": [{"name": "paper", "keep": {"type": "sphere", "center": [0, 0, 0], "radius": 0.1}}],
    "solids": [{"name": "ice", "shape": {"type": "sphere", "center": [0.5, 1, 0.5], "radius": 0.2},
                "keep": {"type": "sphere", "center": [0.5, 1, 0.5], "radius": 0.05}}]})");
  const SceneDef r = parseScene(sceneToJson(s));
  ASSERT_TRUE(r.shells[0].keep.has_value());
  EXPECT_EQ(r.shells[0].keep->radius, 0.1);
  ASSERT_TRUE(r.solids[0].keep.has_value());
  ASSERT_TRUE(r.liquid.has_value());
  ASSERT_TRUE(r.liquid->shape.has_value());
  EXPECT_EQ(r.liquid->particlesPerCell, 16);
  ASSERT_TRUE(r.liquid->velocity.has_value());
  EXPECT_EQ(r.liquid->velocity->flow, PrescribedFlow::Deformation);
  EXPECT_EQ(r.liquid->velocity->period, 3.0);
}

// The liquid's volume control (Kim et al. 2007): off by default, its gains read and written back; gains
// are non-negative rates, and a prescribed velocity (no pressure solve) cannot be volume controlled.
TEST(SceneJson, LiquidVolumeControl) {
  const SceneDef d = parseScene(R"({"liquid": {"shape": {"type": "sphere", "center": [0.5, 0.5, 0.5], "radius": 0.2}}})");
  ASSERT_TRUE(d.liquid.has_value());
  EXPECT_FALSE(d.liquid->volumeControl.enabled);
  const SceneDef s = parseScene(R"({"liquid": {"shape": {"type": "sphere", "center": [0.5, 0.5, 0.5], "radius": 0.2},
    "volume_control": {"enabled": true, "proportional_gain": 40, "integral_gain": 400, "count_spray": false}}})");
  const SceneDef r = parseScene(sceneToJson(s));
  EXPECT_TRUE(d.liquid->volumeControl.countSpray);
  EXPECT_FALSE(r.liquid->volumeControl.countSpray);
  EXPECT_TRUE(r.liquid->volumeControl.enabled);
  EXPECT_EQ(r.liquid->volumeControl.proportionalGain, 40.0);
  EXPECT_EQ(r.liquid->volumeControl.integralGain, 400.0);
  const char* sphere = R"("shape": {"type": "sphere", "center": [0.5, 0.5, 0.5], "radius": 0.2})";
  expectError(std::string(R"({"liquid": {)") + sphere + R"(, "volume_control": {"proportional_gain": -1}}})",
              "/liquid/volume_control/proportional_gain");
  expectError(std::string(R"({"liquid": {)") + sphere + R"(, "volume_control": {"integral_gain": -0.5}}})",
              "/liquid/volume_control/integral_gain");
  expectError(std::string(R"({"liquid": {)") + sphere + R"(, "volume_control": {"gain": 1}}})",
              "/liquid/volume_control/gain");
  expectError(std::string(R"({"liquid": {)") + sphere +
                  R"(, "velocity": {"flow": "deformation", "period": 3}, "volume_control": {"enabled": true}}})",
              "/liquid/volume_control/enabled");
}

// fluid.pressure.unconverged (issue 17): "warn" by default, written into the resolved scene, "error"
// read back; anything else is refused naming the field.
TEST(SceneJson, PressureUnconvergedPolicy) {
  const SceneDef s = parseScene(kMinimal);
  EXPECT_EQ(s.fluid.pressureUnconverged, UnconvergedPolicy::Warn);
  EXPECT_NE(sceneToJson(s).find("\"unconverged\": \"warn\""), std::string::npos) << sceneToJson(s);
  const SceneDef e = parseScene(R"({"fluid": {"pressure": {"max_iterations": 5, "unconverged": "error"}}})");
  EXPECT_EQ(e.fluid.pressureUnconverged, UnconvergedPolicy::Error);
  EXPECT_EQ(e.fluid.pressureMaxIterations, 5);
  EXPECT_EQ(parseScene(sceneToJson(e)).fluid.pressureUnconverged, UnconvergedPolicy::Error);
  expectError(R"({"fluid": {"pressure": {"unconverged": "ignore"}}})", "/fluid/pressure/unconverged");
  expectError(R"({"fluid": {"pressure": {"unconverged": true}}})", "/fluid/pressure/unconverged");
}

TEST(SceneJson, CouplingRigidSolve) {
  const SceneDef s = parseScene(kMinimal);
  EXPECT_FALSE(s.couplingRigidVariational);  // the paper's solve by default
  EXPECT_NE(sceneToJson(s).find("\"coupling_rigid_solve\": \"fluid\""), std::string::npos) << sceneToJson(s);
  const SceneDef r = parseScene(R"({"coupling_rigid_solve": "rigid"})");
  EXPECT_TRUE(r.couplingRigidVariational);
  EXPECT_TRUE(parseScene(sceneToJson(r)).couplingRigidVariational);
  expectError(R"({"coupling_rigid_solve": "variational"})", "/coupling_rigid_solve");
  expectError(R"({"coupling_rigid_solve": 1})", "/coupling_rigid_solve");
}

// Latent heat (issue 12, beyond the paper): off by default, read and written back with the specific heats
// of the liquid and the gas; a negative value, or latent heat on a solid whose melt is not liquid, is
// refused naming the field.
TEST(SceneJson, LatentHeatAndSpecificHeats) {
  const SceneDef s = parseScene(kMinimal);
  EXPECT_DOUBLE_EQ(s.fluid.specificHeat, 1005.0);
  const std::string solid = R"({"name": "ice", "shape": {"type": "box", "center": [0.5, 0.5, 0.5], "size": [0.2, 0.2, 0.2]},
                                "melt_coefficient": 1e-4)";
  const SceneDef l = parseScene(R"({"fluid": {"specific_heat": 1000}, "liquid": {"specific_heat": 4000}, "solids": [)" +
                                solid + R"(, "latent_heat": 3.34e5}]})");
  ASSERT_EQ(l.solids.size(), 1u);
  EXPECT_DOUBLE_EQ(l.solids[0].latentHeat, 3.34e5);
  EXPECT_DOUBLE_EQ(l.liquid->specificHeat, 4000.0);
  const SceneDef back = parseScene(sceneToJson(l));
  EXPECT_DOUBLE_EQ(back.solids[0].latentHeat, 3.34e5);
  EXPECT_DOUBLE_EQ(back.fluid.specificHeat, 1000.0);
  EXPECT_DOUBLE_EQ(back.liquid->specificHeat, 4000.0);
  EXPECT_DOUBLE_EQ(parseScene(R"({"solids": [)" + solid + "}]}").solids[0].latentHeat, 0.0);
  expectError(R"({"solids": [)" + solid + R"(, "latent_heat": -1}]})", "/solids/0/latent_heat");
  expectError(R"({"solids": [)" + solid + R"(, "latent_heat": 3.34e5, "melt_into_liquid": false}]})", "/solids/0/latent_heat");
  expectError(R"({"fluid": {"specific_heat": 0}})", "/fluid/specific_heat");
}

// A number beyond a double's range is bad input like any other: the parser's error names where it was
// (issue 15; nlohmann raises it mid-parse, so a parser callback keeps the JSON pointer).
TEST(SceneJson, ANumberTooLargeForADoubleNamesItsPath) {
  expectError(R"({"fps": 1e999})", "/fps");
  expectError(R"({"fluid": {"size": [1, 1e999, 1]}})", "/fluid/size/1");
  expectError(R"({"solids": [{"name": "a"}, {"name": "b", "shape": {"type": "sphere", "radius": -1e999}}]})",
              "/solids/1/shape/radius");
  expectError(R"({"fluid": {"size": [1, 2, }})", "/fluid/size/2");  // malformed mid-array
}

TEST(SceneJson, BadInputNamesTheField) {
  expectError("{\"name\": \"t\", ", "");                                         // malformed
  expectError(R"({"fps": 24, "fsp": 1})", "/fsp");                               // unknown key
  expectError(R"({"liquid": {"shape": {"type": "sphere", "radius": 0.1}, "partcles": true}})", "/liquid/partcles");
  expectError(R"({"liquid": {"velocity": {"period": 1}}})", "/liquid/velocity/flow");
  expectError(R"({"liquid": {"velocity": {"flow": "swirl"}}})", "/liquid/velocity/flow");
  expectError(R"({"liquid": {"particles_per_cell": 0, "shape": {"type": "sphere", "center": [0.5, 1, 0.5], "radius": 0.2}}})",
              "/liquid/particles_per_cell");
  expectError(R"({"liquid": {}})", "/liquid/shape");                              // nothing would ever be liquid
  expectError(R"({"sources": [{"kind": "liquid", "shape": {"type": "sphere", "center": [0.5, 1, 0.5], "radius": 0.2}}]})",
              "/sources/0/kind");                                                 // liquid source without a liquid
  expectError(R"({"fluid": {"resolutoin": 8}})", "/fluid/resolutoin");           // unknown nested key
  expectError(R"({"fps": "fast"})", "/fps");                                     // wrong type
  expectError(R"({"frames": 2.5})", "/frames");
  expectError(R"({"fluid": {"resolution": 0}})", "/fluid/resolution");           // non-positive resolution
  expectError(R"({"fluid": {"resolution": -4}})", "/fluid/resolution");
  expectError(R"({"fps": 0})", "/fps");                                          // non-positive fps
  expectError(R"({"max_dt": -0.1})", "/max_dt");                                 // non-positive dt
  expectError(R"({"fluid": {"size": [1, 0, 1]}})", "/fluid/size/1");
  expectError(R"({"fluid": {"boundary": {"y+": "leaky"}}})", "/fluid/boundary/y+");
  expectError(R"({"sources": [{"shape": {"type": "sphere", "center": [5, 5, 5], "radius": 0.1}}]})",
              "/sources/0/shape");                                               // emitter outside the domain
  expectError(R"({"sources": [{"shape": {"type": "sphere", "radius": -1}}]})", "/sources/0/shape/radius");
  expectError(R"({"sources": [{"shape": {"type": "blob"}}]})", "/sources/0/shape/type");
  expectError(R"({"sources": [{"kind": "fuel", "shape": {"type": "sphere", "center": [0.5, 0.5, 0.5]}}]})",
              "/sources/0/kind");                                                // fuel without a fire section
  expectError(R"({"sources": [{"rate": 1}]})", "/sources/0/shape");
  expectError(R"({"fire": {"density_ratio": 0.5}})", "/fire/density_ratio");
  expectError(R"({"obstacles": [{"shape": {"type": "box", "center": [9, 9, 9], "size": [1, 1, 1]}}]})",
              "/obstacles/0/shape");
  expectError(R"({"fluid": {"pressure": {"tolerance": 2}}})", "/fluid/pressure/tolerance");
  const std::string torus = R"("shape": {"type": "torus", "radius": 0.3, "minor_radius": 0.1})";
  expectError(R"({"solids": [{)" + torus + "}]}", "/solids/0/name");
  expectError(R"({"solids": [{"name": "t", )" + torus + R"(, "lattice_spacing": -1}]})", "/solids/0/lattice_spacing");
  expectError(R"({"solids": [{"name": "t", )" + torus + R"(, "refinement_levels": 9}]})", "/solids/0/refinement_levels");
  expectError(R"({"solids": [{"name": "t", "shape": {"type": "plane"}}]})", "/solids/0/shape");
  expectError(R"({"solids": [{"name": "fluid", )" + torus + "}]}", "/solids/0/name");
  expectError(R"({"solids": [{"name": "t", )" + torus + "}, {\"name\": \"t\", " + torus + "}]}", "/solids/1/name");
}


// A shape from an OBJ file, found next to the scene file: a 0.2 m cube whose distance grid (5 mm voxels,
// 4 cells of exact band) matches the box's distance within the band to a fraction of a voxel, keeps the
// sign beyond it, and bounds the distance outside the sampled box. The resolved scene names the file
// absolutely and reloads; a missing file is refused at its field; the dynamics fields round-trip.
TEST(SceneJson, MeshShapesComeFromObjFilesNextToTheScene) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "meltburn_scene_mesh_test";
  std::filesystem::create_directories(dir / "m");
  {
    std::ofstream obj(dir / "m" / "cube.obj");
    for (int v = 0; v < 8; ++v) obj << "v " << (v & 4 ? 0.1 : -0.1) << " " << (v & 2 ? 0.1 : -0.1) << " " << (v & 1 ? 0.1 : -0.1) << "\n";
    obj << "f 1 2 4 3\nf 5 7 8 6\nf 1 5 6 2\nf 3 4 8 7\nf 1 3 7 5\nf 2 6 8 4\n";
  }
  const std::string text = R"({"name": "m", "fluid": {"resolution": 8, "size": [1, 1, 1], "origin": [-0.5, -0.5, -0.5]},
    "kinematic_objects": [{"name": "cube", "shape": {"type": "mesh", "file": "m/cube.obj", "voxel_size": 0.005, "center": [0.1, 0, 0]},
                           "path": [{"time": 0, "offset": [0, 0, 0]}, {"time": 1, "offset": [0, 0.5, 0]}]}],
    "solids": [{"name": "s", "shape": {"type": "box", "center": [0, 0.3, 0], "size": [0.1, 0.1, 0.1]},
                "dynamics": {"kind": "rigid", "density": 917, "rotation_axis": [0, 0, 2], "rotation_degrees": 30}}],
    "shells": [{"name": "c", "size": [0.4, 0.4], "center": [0, 0.4, 0], "v_axis": [0, 0, 1],
                "cloth": {"pins": [[-0.2, -0.2], [0.2, 0.2]], "density": 0.2}}]})";
  { std::ofstream(dir / "scene.json") << text; }
  const SceneDef s = loadScene(dir / "scene.json");
  const ShapeDef& cube = s.kinematics.at(0).shape;
  ASSERT_EQ(cube.kind, ShapeKind::Mesh);
  ASSERT_TRUE(cube.mesh);
  const Vec3d c(0.1, 0, 0);
  EXPECT_NEAR(signedDistance(cube, c + Vec3d(0.11, 0.0, 0.0)), 0.01, 0.0025);
  EXPECT_NEAR(signedDistance(cube, c + Vec3d(0.0, 0.085, 0.0)), -0.015, 0.0025);
  EXPECT_NEAR(signedDistance(cube, c + Vec3d(0.03, -0.02, 0.11)), 0.01, 0.0025);
  EXPECT_LT(signedDistance(cube, c), 0.0);
  EXPECT_GT(signedDistance(cube, c + Vec3d(1.0, 0.0, 0.0)), 0.8);
  Vec3d lo, hi;
  shapeBounds(cube, lo, hi);
  EXPECT_NEAR(lo.x(), 0.0, 1e-6);
  EXPECT_NEAR(hi.y(), 0.1, 1e-6);
  EXPECT_EQ(s.solids[0].dynamics.kind, SolidMotionKind::Rigid);
  EXPECT_NEAR(s.solids[0].dynamics.rotationAxis.z(), 1.0, 1e-12);
  ASSERT_TRUE(s.shells[0].cloth);
  EXPECT_EQ(s.shells[0].cloth->pins.size(), 2u);
  // The resolved scene reloads from anywhere (the file is named absolutely) and prints the same.
  const std::string resolved = sceneToJson(s);
  EXPECT_NE(resolved.find((dir / "m" / "cube.obj").lexically_normal().string()), std::string::npos);
  EXPECT_EQ(sceneToJson(parseScene(resolved)), resolved);
  std::string missing = text;
  missing.replace(missing.find("m/cube.obj"), 10, "m/none.obj");
  { std::ofstream(dir / "missing.json") << missing; }
  try {
    loadScene(dir / "missing.json");
    ADD_FAILURE() << "a missing OBJ file was accepted";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.path, "/kinematic_objects/0/shape/file") << e.what();
  }
  std::filesystem::remove_all(dir);
}

TEST(SceneJson, BadDynamicsNamesTheField) {
  expectError(R"({"solids": [{"name": "a", "shape": {"type": "box", "size": [0.1, 0.1, 0.1]}, "dynamics": {"density": 1}}]})",
              "/solids/0/dynamics/kind");
  expectError(R"({"solids": [{"name": "a", "shape": {"type": "box", "size": [0.1, 0.1, 0.1]}, "dynamics": {"kind": "soft"}}]})",
              "/solids/0/dynamics/kind");
  expectError(R"({"solids": [{"name": "a", "shape": {"type": "box", "size": [0.1, 0.1, 0.1]}, "dynamics": {"kind": "deformable", "poisson_ratio": 0.5}}]})",
              "/solids/0/dynamics/poisson_ratio");
  expectError(R"({"solids": [{"name": "a", "shape": {"type": "box", "size": [0.1, 0.1, 0.1]}, "dynamics": {"kind": "rigid", "restitution": 2}}]})",
              "/solids/0/dynamics/restitution");
  expectError(R"({"shells": [{"name": "c", "cloth": {"pins": [[2, 0]]}}]})", "/shells/0/cloth/pins/0");
  expectError(R"({"shells": [{"name": "c", "cloth": {"stretch_stiffness": 0}}]})", "/shells/0/cloth/stretch_stiffness");
  expectError(R"({"kinematic_objects": [{"name": "k"}]})", "/kinematic_objects/0/shape");
  expectError(R"({"kinematic_objects": [{"name": "k", "shape": {"type": "plane", "normal": [0, 1, 0]}, "path": [{"time": 1}, {"time": 0}]}]})",
              "/kinematic_objects/0/path/1/time");
  expectError(R"({"kinematic_objects": [{"name": "k", "shape": {"type": "mesh", "file": "x.obj"}}]})",
              "/kinematic_objects/0/shape/voxel_size");
}

// A mesh shape at the loader's cap of 1.5e8 distance cells: the table of scenes/meshes at 1.02 mm is 601 x 405
// x 601 = 1.46e8 cells and loads, every value within the band, the inside (the cells below 0) the table's
// volume; at 1 mm (1.54e8) it is refused naming its voxel_size. The dense copy from OpenVDB at this size took 62 s in the fuzz build before
// it went leaf by leaf (docs/HARDENING.md).
TEST(SceneJson, AMeshShapeAtTheCellCapLoadsAndAFinerOneIsRefusedNamingItsVoxelSize) {
  const std::string table = std::string(MELTBURN_SOURCE_DIR) + "/scenes/meshes/table.obj";
  const auto scene = [&](const char* voxel) {
    return R"({"name": "cap", "fluid": {"resolution": 8, "size": [1, 1, 1], "origin": [-0.5, 0, -0.5]},
      "kinematic_objects": [{"name": "table", "shape": {"type": "mesh", "file": ")" + table + R"(", "voxel_size": )" +
           voxel + "}}]}";
  };
  const SceneDef s = parseScene(scene("0.00102"));
  const ShapeMesh& m = *s.kinematics.at(0).shape.mesh;
  ASSERT_EQ(m.grid.nx, 601);
  ASSERT_EQ(m.grid.ny, 405);
  ASSERT_EQ(m.grid.nz, 601);
  const float band = float(m.band * m.grid.dx);
  std::size_t inside = 0, outOfBand = 0;
  for (const float v : m.phi.data) {
    inside += v < 0.0f;
    outOfBand += !(std::abs(v) <= band);
  }
  // The table's solid: a 0.6 x 0.05 x 0.6 m top and four 0.05 x 0.05 m legs reaching 0.35 m up to it.
  const double volume = 0.6 * 0.05 * 0.6 + 4 * 0.05 * 0.05 * 0.35;
  const double cells = double(inside) * m.grid.dx * m.grid.dx * m.grid.dx;
  std::printf("table at 1.02 mm: %zu inside cells, %.6f m^3 against %.6f (%+.3f%%)\n", inside, cells, volume,
              100 * (cells / volume - 1));
  EXPECT_EQ(outOfBand, 0u);
  // A cell counts by its centre, so each face of the table is off by its area times its offset from the
  // nearest plane of cell faces (measured -0.12% in all); a wrongly filled tile of the copy would be 8^3 or
  // 128^3 cells, 0.5 or 2200 cm^3, against 215 cm^3 for this 1%.
  EXPECT_NEAR(cells / volume, 1.0, 0.01);
  ShapeDef shape = s.kinematics.at(0).shape;
  EXPECT_FLOAT_EQ(float(signedDistance(shape, Vec3d(0.0, 0.375, 0.0))), -band);  // the middle of the top
  EXPECT_FLOAT_EQ(float(signedDistance(shape, Vec3d(0.0, 0.2, 0.0))), band);     // under it, between the legs
  expectError(scene("0.001"), "/kinematic_objects/0/shape/voxel_size");
}

// Scales OpenVDB cannot transform (kVdbMinVoxelSize, 1.5e-5 m) are refused at load, naming the field: a fluid
// of 12.5 um cells used to run and then stop with exit 1 writing its first frame ("Non-zero scale values
// required"), and a mesh voxel that small reached OpenVDB's exception.
TEST(SceneJson, ScalesTheOpenVdbFilesCannotHoldAreRefusedNamingTheField) {
  expectError(R"({"name": "t", "fluid": {"resolution": 8, "size": [1e-4, 1e-4, 1e-4]}})", "/fluid/resolution");
  EXPECT_NO_THROW(parseScene(R"({"name": "t", "fluid": {"resolution": 8, "size": [1.2e-4, 1.2e-4, 1.2e-4]}})"));
  expectError(R"({"name": "t", "fluid": {"resolution": 8, "size": [1, 1, 1]},
    "kinematic_objects": [{"name": "k", "shape": {"type": "mesh", "file": "x.obj", "voxel_size": 1e-6}}]})",
              "/kinematic_objects/0/shape/voxel_size");
}

// The preview's camera (issue 14): optional; position and look_at required inside it.
TEST(SceneJson, CameraIsReadValidatedAndKeptInTheResolvedScene) {
  const SceneDef none = parseScene(kMinimal);
  EXPECT_FALSE(none.camera.has_value());
  EXPECT_EQ(sceneToJson(none).find("\"camera\""), std::string::npos);
  const std::string withCamera = std::string(kMinimal).substr(0, std::string(kMinimal).size() - 1) +
                                 R"(, "camera": {"position": [0.5, 1, 3], "look_at": [0.5, 0.5, 0.5], "fov": 30}})";
  const SceneDef s = parseScene(withCamera);
  ASSERT_TRUE(s.camera.has_value());
  EXPECT_EQ(s.camera->position, Vec3d(0.5, 1, 3));
  EXPECT_EQ(s.camera->lookAt, Vec3d(0.5, 0.5, 0.5));
  EXPECT_EQ(s.camera->fov, 30.0);
  EXPECT_EQ(sceneToJson(parseScene(sceneToJson(s))), sceneToJson(s));
  expectError(R"({"camera": {"position": [0, 0, 3]}})", "/camera/look_at");
  expectError(R"({"camera": {"look_at": [0, 0, 3]}})", "/camera/position");
  expectError(R"({"camera": {"position": [0, 0, 3], "look_at": [0, 0, 3]}})", "/camera/look_at");
  expectError(R"({"camera": {"position": [0, 0, 3], "look_at": [0, 0, 0], "fov": 180}})", "/camera/fov");
  expectError(R"({"camera": {"position": [0, 0, 3], "look_at": [0, 0, 0], "fov": "wide"}})", "/camera/fov");
  expectError(R"({"camera": {"position": [0, 0], "look_at": [0, 0, 0]}})", "/camera/position");
  expectError(R"({"camera": {"position": [0, 0, 3], "look_at": [0, 0, 0], "zoom": 2}})", "/camera/zoom");
  expectError(R"({"camera": [0, 0, 3]})", "/camera");
}

}  // namespace
}  // namespace mb
