// The meltburn command's contracts (DESIGN.md part 3): what a run writes, resume equivalence, exit
// codes and messages for bad input (nothing written) and for failures while running.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "engine/io/ply_io.h"
#include "engine/io/vdb_io.h"

namespace fs = std::filesystem;

namespace {

struct Result {
  int code;
  std::string err;
};

fs::path tempDir(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("meltburn_runner_test_" + std::to_string(::getpid())) / name;
  fs::remove_all(p);
  fs::create_directories(p.parent_path());
  return p;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

Result cli(const std::string& args) {
  const fs::path errFile = fs::temp_directory_path() / ("meltburn_cli_" + std::to_string(::getpid()) + ".err");
  const std::string cmd = std::string(MELTBURN_CLI) + " " + args + " 2> " + errFile.string() + " > /dev/null";
  const int status = std::system(cmd.c_str());
  return {WEXITSTATUS(status), slurp(errFile)};
}

fs::path writeScene(const std::string& name, const std::string& text) {
  const fs::path p = tempDir(name + ".json");
  std::ofstream(p) << text;
  return p;
}

std::string scenePath(const char* name) { return std::string(MELTBURN_SOURCE_DIR) + "/scenes/" + name + ".json"; }

// The stats file's lines as written (bytes, not parsed): a line carries the frame's wall time, so a frame that
// was run again never reproduces its line.
std::vector<std::string> statsLines(const fs::path& dir) {
  std::vector<std::string> out;
  std::istringstream in(slurp(dir / "stats.jsonl"));
  for (std::string line; std::getline(in, line);) out.push_back(line);
  return out;
}

// A resume continues the bake: the `kept` frames before its checkpoint are not run again, so their stats
// lines stay byte for byte what the first run wrote. (A --resume that restarted from frame 0 would reach
// the same hashes, being deterministic, and only this check tells it apart.)
void expectLinesKept(const std::vector<std::string>& before, const std::vector<std::string>& after, int kept) {
  ASSERT_GE(before.size(), std::size_t(kept));
  ASSERT_GE(after.size(), std::size_t(kept));
  for (int i = 0; i < kept; ++i) EXPECT_EQ(after[i], before[i]) << "stats line of frame " << i + 1 << " was rewritten";
}

std::vector<nlohmann::json> stats(const fs::path& dir) {
  std::vector<nlohmann::json> out;
  std::istringstream in(slurp(dir / "stats.jsonl"));
  for (std::string line; std::getline(in, line);) out.push_back(nlohmann::json::parse(line));
  return out;
}

// A small plume: the shipped scene at a low resolution.
fs::path smallPlume() {
  nlohmann::json j = nlohmann::json::parse(slurp(scenePath("smoke_plume")));
  j["fluid"]["resolution"] = 16;
  return writeScene("small_plume", j.dump());
}

TEST(Runner, WritesFramesCheckpointsStatsAndTheMarker) {
  const fs::path out = tempDir("run");
  const Result r = cli("run " + smallPlume().string() + " --out " + out.string() + " --frames 3 --quiet");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(r.err.empty()) << "--quiet printed: " << r.err;
  EXPECT_TRUE(fs::exists(out / "scene.json"));
  for (int f = 1; f <= 3; ++f) EXPECT_TRUE(fs::exists(out / "frames" / ("fluid.000" + std::to_string(f) + ".vdb")));
  EXPECT_TRUE(fs::exists(out / "checkpoints" / "state.0003.h5"));
  EXPECT_EQ(slurp(out / "last_frame"), "3\n");
  const auto s = stats(out);
  ASSERT_EQ(s.size(), 3u);
  for (const char* key : {"frame", "time", "substeps", "wall_s", "system_s", "threads", "max_velocity",
                          "max_divergence", "state_hash"})
    EXPECT_TRUE(s[2].contains(key)) << key;
  EXPECT_FALSE(s[2].contains("fuel_volume"));  // no fire in this scene: left out, not zero
  EXPECT_FALSE(s[2].contains("liquid_volume"));
  EXPECT_EQ(s[2]["frame"], 3);
  for (const auto& entry : fs::recursive_directory_iterator(out))
    EXPECT_EQ(entry.path().filename().string().find(".tmp."), std::string::npos) << entry.path();
}

// A small dam break: the liquid's outputs, and a resume through an HDF5 checkpoint of particle arrays
// whose lengths changed during the run.
TEST(Runner, LiquidRunWritesTheSurfaceTheSprayAndParticleCountsAndResumes) {
  nlohmann::json j = nlohmann::json::parse(slurp(scenePath("dam_break")));
  j["fluid"]["resolution"] = 16;
  j["liquid"]["particles_per_cell"] = 16;
  const fs::path scene = writeScene("small_dam", j.dump());
  const fs::path whole = tempDir("dam_whole"), parts = tempDir("dam_parts");
  ASSERT_EQ(cli("run " + scene.string() + " --out " + whole.string() + " --frames 6 --quiet").code, 0);
  const mb::VdbFileInfo info = mb::readVdbInfo(whole / "frames" / "fluid.0006.vdb");
  bool surface = false;
  for (const auto& gi : info.grids)
    if (gi.name == "surface") {
      surface = true;
      EXPECT_EQ(gi.gridClass, "level set");
      EXPECT_GT(gi.activeVoxels, 0u);
    }
  EXPECT_TRUE(surface);
  for (const auto& gi : info.grids) EXPECT_NE(gi.name, "density") << "no smoke in a liquid scene";
  const mb::PlyMesh spray = mb::readPly(whole / "frames" / "particles.0006.ply");
  EXPECT_TRUE(spray.faces.empty());
  ASSERT_EQ(spray.vertexProps.size(), 4u);
  EXPECT_EQ(spray.vertexProps[0].first, "vx");
  EXPECT_EQ(spray.vertexProps[3].first, "radius");
  const auto s = stats(whole);
  ASSERT_EQ(s.size(), 6u);
  EXPECT_GT(s[5]["liquid_volume"].get<double>(), 0.0);
  // The spray's volume: removed particles times dx^3 / particles_per_cell (dx = 2 m / 16 here).
  EXPECT_NEAR(s[5]["spray_volume"].get<double>(), double(spray.vertices.size()) * 0.125 * 0.125 * 0.125 / 16.0, 1e-12);
  EXPECT_EQ(s[5]["particles"]["removed"].get<std::size_t>(), spray.vertices.size());
  EXPECT_GT(s[5]["particles"]["negative"].get<std::size_t>(), 0u);
  EXPECT_GT(s[5]["particles"]["positive"].get<std::size_t>(), 0u);

  ASSERT_EQ(cli("run " + scene.string() + " --out " + parts.string() + " --frames 3 --quiet").code, 0);
  const auto before = statsLines(parts);
  const Result r = cli("run " + scene.string() + " --out " + parts.string() + " --frames 6 --resume --quiet");
  ASSERT_EQ(r.code, 0) << r.err;
  expectLinesKept(before, statsLines(parts), 3);
  const auto b = stats(parts);
  ASSERT_EQ(b.size(), 6u);
  for (int i = 0; i < 6; ++i) EXPECT_EQ(s[i]["state_hash"], b[i]["state_hash"]) << "frame " << i + 1;
}

// A moving solid's surface PLY carries the velocity of every vertex (issue 5): the elastic torus is still
// in free fall at frame 2, every vertex moving at its launch speed sideways and -g t down; a resumed run
// of the deformable body reaches the same hashes.
TEST(Runner, MovingSolidWritesItsSurfaceWithVelocityAndResumes) {
  nlohmann::json j = nlohmann::json::parse(slurp(scenePath("elastic_torus")));
  j["solids"][0]["lattice_spacing"] = 0.08;
  const fs::path scene = writeScene("small_torus", j.dump());
  const fs::path whole = tempDir("torus_whole"), parts = tempDir("torus_parts");
  ASSERT_EQ(cli("run " + scene.string() + " --out " + whole.string() + " --frames 4 --quiet").code, 0);
  const mb::PlyMesh m = mb::readPly(whole / "frames" / "torus.0002.ply");
  ASSERT_GT(m.vertices.size(), 100u);
  ASSERT_EQ(m.vertexProps.size(), 5u);
  EXPECT_EQ(m.vertexProps[2].first, "vx");
  EXPECT_EQ(m.vertexProps[3].first, "vy");
  EXPECT_EQ(m.vertexProps[4].first, "vz");
  const double vx = j["solids"][0]["dynamics"]["velocity"][0].get<double>(), vy = -9.81 * 2.0 / 24.0;
  for (std::size_t i = 0; i < m.vertices.size(); ++i) {
    EXPECT_NEAR(m.vertexProps[2].second[i], vx, 1e-3 * vx);
    EXPECT_NEAR(m.vertexProps[3].second[i], vy, 1e-3 * std::abs(vy));
    EXPECT_NEAR(m.vertexProps[4].second[i], 0.0, 1e-3);
  }
  const auto s = stats(whole);
  ASSERT_EQ(s.size(), 4u);
  EXPECT_GT(s[3]["solid_elements"]["torus"].get<int>(), 0);
  ASSERT_EQ(cli("run " + scene.string() + " --out " + parts.string() + " --frames 2 --quiet").code, 0);
  const auto before = statsLines(parts);
  const Result r = cli("run " + scene.string() + " --out " + parts.string() + " --frames 4 --resume --quiet");
  ASSERT_EQ(r.code, 0) << r.err;
  expectLinesKept(before, statsLines(parts), 2);
  const auto b = stats(parts);
  ASSERT_EQ(b.size(), 4u);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(s[i]["state_hash"], b[i]["state_hash"]) << "frame " << i + 1;
}

// The command's resume and --threads on the small plume. (The engine's own checks of the same scene,
// tests/core/simulation_test.cpp, cover an in-process resume and 1 vs 2 threads; this test runs the
// bake at 1 thread and resumes it at 2, so the flag reaches the engine and the hashes still agree.)
TEST(Runner, KilledRunResumesToTheSameHashWithSparseCheckpoints) {
  // Checkpoints every 3 frames: a kill after frame 4 resumes from frame 3 and recomputes frame 4.
  nlohmann::json j = nlohmann::json::parse(slurp(smallPlume()));
  j["output"]["checkpoint_every"] = 3;
  j["output"]["keep_checkpoints"] = 0;
  const fs::path scene = writeScene("sparse", j.dump());
  const fs::path whole = tempDir("sparse_whole"), killed = tempDir("sparse_killed");
  ASSERT_EQ(cli("run " + scene.string() + " --out " + whole.string() + " --frames 8 --threads 1 --quiet").code, 0);
  // Start a long bake in the background and kill -9 it once it has committed a few frames.
  const std::string cmd = std::string(MELTBURN_CLI) + " run " + scene.string() + " --out " + killed.string() +
                          " --frames 400 --quiet & pid=$!; for i in $(seq 1 600); do "
                          "[ -f " + (killed / "last_frame").string() + " ] && [ \"$(cat " +
                          (killed / "last_frame").string() + ")\" -ge 4 ] && break; sleep 0.02; done; "
                          "kill -9 $pid; wait $pid 2>/dev/null; true";
  ASSERT_EQ(std::system(("bash -c '" + cmd + "'").c_str()), 0);
  const int last = std::stoi(slurp(killed / "last_frame"));
  ASSERT_GE(last, 4);
  ASSERT_LT(last, 400);
  const auto before = statsLines(killed);
  const Result r =
      cli("run " + scene.string() + " --out " + killed.string() + " --frames 8 --threads 2 --resume --quiet");
  // Resuming a bake that went further than 8 frames with --frames 8 must still be consistent: it restarts
  // from the newest checkpoint at or before frame 8.
  ASSERT_EQ(r.code, 0) << r.err;
  const auto a = stats(whole), b = stats(killed);
  ASSERT_EQ(b.size(), 8u);
  for (int i = 0; i < 8; ++i) EXPECT_EQ(a[i]["state_hash"], b[i]["state_hash"]) << "frame " << i + 1;
  // The newest checkpoint at or before frame min(last, 8) is the resume point; the frames up to it are kept.
  const int resumedFrom = 3 * (std::min(last, 8) / 3);
  expectLinesKept(before, statsLines(killed), resumedFrom);
  EXPECT_EQ(a[7]["threads"], 1);
  EXPECT_EQ(b[7]["threads"], 2);
  for (const auto& entry : fs::recursive_directory_iterator(killed))
    EXPECT_EQ(entry.path().filename().string().find(".tmp."), std::string::npos) << entry.path();
}

// A bake killed before its first frame was committed: --resume starts it from the beginning, says so on
// stderr (even with --quiet), and reaches the uninterrupted bake's hash. It used to refuse with exit 2
// ("nothing to resume"). A different scene in the folder is still refused.
TEST(Runner, ResumeBeforeTheFirstCommittedFrameStartsFromTheBeginning) {
  const fs::path whole = tempDir("fresh_whole"), killed = tempDir("fresh_killed");
  ASSERT_EQ(cli("run " + smallPlume().string() + " --out " + whole.string() + " --frames 2 --quiet").code, 0);
  fs::create_directories(killed);  // what a kill during frame 1 leaves: the folder, no marker
  const Result r = cli("run " + smallPlume().string() + " --out " + killed.string() + " --frames 2 --resume --quiet");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("no committed frame"), std::string::npos) << r.err;
  EXPECT_EQ(slurp(killed / "last_frame"), "2\n");
  const auto a = stats(whole), b = stats(killed);
  ASSERT_EQ(b.size(), 2u);
  EXPECT_EQ(a[1]["state_hash"], b[1]["state_hash"]);
  // The folder now holds this scene: another one is refused, with nothing written.
  nlohmann::json j = nlohmann::json::parse(slurp(smallPlume()));
  j["fps"] = 30;
  const fs::path other = writeScene("other_plume", j.dump());
  fs::remove(killed / "last_frame");
  const Result refused = cli("run " + other.string() + " --out " + killed.string() + " --frames 2 --resume --quiet");
  EXPECT_EQ(refused.code, 2) << refused.err;
  EXPECT_NE(refused.err.find("scene differs"), std::string::npos) << refused.err;
}

TEST(Runner, BadSceneExitsTwoNamesTheFieldAndWritesNothing) {
  const std::pair<std::string, std::string> cases[] = {
      {"{\"fps\": 24,", "malformed JSON"},
      {R"({"fluid": {"resolution": 0}})", "/fluid/resolution"},
      {R"({"colour": "red"})", "/colour"},
      {R"({"fps": "24"})", "/fps"},
      {R"({"max_dt": 0})", "/max_dt"},
      {R"({"fps": -1})", "/fps"},
      {R"({"sources": [{"shape": {"type": "sphere", "center": [3, 3, 3], "radius": 0.1}}]})", "/sources/0/shape"},
  };
  for (const auto& [text, field] : cases) {
    const fs::path out = tempDir("bad");
    const Result r = cli("run " + writeScene("bad", text).string() + " --out " + out.string());
    EXPECT_EQ(r.code, 2) << text;
    EXPECT_NE(r.err.find(field), std::string::npos) << "message '" << r.err << "' lacks " << field;
    EXPECT_FALSE(fs::exists(out)) << text;
  }
  const Result frames0 = cli("run " + scenePath("smoke_plume") + " --frames 0");
  EXPECT_EQ(frames0.code, 2);
  EXPECT_NE(frames0.err.find("--frames: must be at least 1"), std::string::npos) << frames0.err;
  const Result huge = cli("run " + writeScene("huge", R"({"fps": 1e999})").string());
  EXPECT_EQ(huge.code, 2);
  EXPECT_NE(huge.err.find("too large for a double"), std::string::npos) << huge.err;
  const Result dir = cli("run " + fs::temp_directory_path().string());
  EXPECT_EQ(dir.code, 2);
  EXPECT_NE(dir.err.find("is a directory"), std::string::npos) << dir.err;
  EXPECT_EQ(cli("run /no/such/scene.json").code, 2);
  EXPECT_EQ(cli("frobnicate").code, 2);
}

TEST(Runner, NonFiniteValueExitsOneAndKeepsTheLastCommittedFrame) {
  // Frame 1 is quiet; at frame 2 a source switches on whose buoyancy overflows float: the velocity
  // system produces Inf and the run must stop there with frame 1 intact.
  nlohmann::json j = nlohmann::json::parse(slurp(scenePath("smoke_plume")));
  j["fluid"]["resolution"] = 16;
  j["fluid"]["buoyancy_temperature"] = 1e38;
  j["sources"][0]["start"] = 0.05;
  const fs::path out = tempDir("nan");
  const Result r = cli("run " + writeScene("nan", j.dump()).string() + " --out " + out.string() + " --frames 3 --quiet");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("system 'velocity'"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("frame 2"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("cell ("), std::string::npos) << r.err;
  EXPECT_EQ(slurp(out / "last_frame"), "1\n");
  EXPECT_TRUE(fs::exists(out / "frames" / "fluid.0001.vdb"));
  EXPECT_FALSE(fs::exists(out / "frames" / "fluid.0002.vdb"));
  EXPECT_EQ(stats(out).size(), 1u);
}

TEST(Runner, CheckAndGraphCommands) {
  EXPECT_EQ(cli("check " + scenePath("fire_burner")).code, 0);
  const fs::path dot = tempDir("graph.dot");
  const std::string cmd = std::string(MELTBURN_CLI) + " graph " + scenePath("fire_burner") + " > " + dot.string();
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  const std::string text = slurp(dot);
  EXPECT_NE(text.find("digraph step"), std::string::npos);
  EXPECT_NE(text.find("combustion"), std::string::npos);
  EXPECT_NE(text.find("->"), std::string::npos);
}

}  // namespace
