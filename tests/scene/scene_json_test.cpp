#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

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

TEST(SceneJson, EveryShippedSceneLoadsAndRoundTrips) {
  int count = 0;
  for (const auto& e : std::filesystem::directory_iterator(std::string(MELTBURN_SOURCE_DIR) + "/scenes")) {
    if (e.path().extension() != ".json") continue;
    const SceneDef s = loadScene(e.path());
    EXPECT_EQ(s.name, e.path().stem().string());
    const std::string resolved = sceneToJson(s);
    EXPECT_EQ(sceneToJson(parseScene(resolved)), resolved) << e.path();
    ++count;
  }
  EXPECT_GE(count, 10);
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

}  // namespace
}  // namespace mb
