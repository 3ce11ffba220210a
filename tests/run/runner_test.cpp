// The meltburn command's contracts (DESIGN.md part 3): what a run writes, resume equivalence, exit
// codes and messages for bad input (nothing written) and for failures while running.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <fcntl.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "engine/io/atomic_file.h"
#include "engine/io/checkpoint.h"
#include "engine/io/ply_io.h"
#include "engine/io/vdb_io.h"
#include "engine/run/runner.h"
#include "engine/scene/scene_json.h"

namespace fs = std::filesystem;

namespace {

struct Result {
  int code;
  std::string err;
};

fs::path processTempDir() {
  return fs::temp_directory_path() / ("meltburn_runner_test_" + std::to_string(::getpid()));
}

// The process's scenes, bakes and stderr captures go when it ends (ctest runs one process per test; left
// behind they came to a gigabyte of /tmp over a few hundred runs).
struct RemoveTempFiles : ::testing::Environment {
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(processTempDir(), ec);
    const std::string pid = std::to_string(::getpid());
    for (const char* suffix : {".err", ".limited.err"})
      fs::remove(fs::temp_directory_path() / ("meltburn_cli_" + pid + suffix), ec);
  }
};
[[maybe_unused]] ::testing::Environment* const kRemoveTempFiles = ::testing::AddGlobalTestEnvironment(new RemoveTempFiles);

fs::path tempDir(const std::string& name) {
  const fs::path p = processTempDir() / name;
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

// A burning shell's PLY (issue 13): per vertex its temperature, its reaction coordinate Y and whether it
// burns (0 in the prescored region); stats.jsonl counts the area burnt and the fuel released.
TEST(Runner, BurningSheetWritesItsReactionAndWhereItBurns) {
  nlohmann::json j = nlohmann::json::parse(slurp(scenePath("paper/burning_prescored_sheet")));
  j["fluid"]["resolution"] = 12;
  j["shells"][0]["combustion"]["ignite"][0]["radius"] = 1.0;  // the whole sheet burns from the start
  j["shells"][0]["combustion"]["ignite"][0]["time"] = 0.0;
  const fs::path scene = writeScene("small_burning_sheet", j.dump());
  const fs::path out = tempDir("burning_sheet");
  const Result r = cli("run " + scene.string() + " --out " + out.string() + " --frames 3 --quiet");
  ASSERT_EQ(r.code, 0) << r.err;
  const mb::PlyMesh m = mb::readPly(out / "frames" / "sheet.0003.ply");
  ASSERT_GT(m.vertices.size(), 100u);
  ASSERT_EQ(m.vertexProps.size(), 6u);
  EXPECT_EQ(m.vertexProps[0].first, "temperature");
  EXPECT_EQ(m.vertexProps[1].first, "reaction");
  EXPECT_EQ(m.vertexProps[5].first, "burns");
  int burning = 0, kept = 0;
  for (std::size_t i = 0; i < m.vertices.size(); ++i) {
    const float Y = m.vertexProps[1].second[i], burns = m.vertexProps[5].second[i];
    // The ring of the prescored region: between radii 0.13 and 0.2 of material (0, 0.05), the sheet's
    // centre at world (0, 0.85). Well inside it nothing reacts; elsewhere everything lit does.
    const double rad = std::hypot(double(m.vertices[i].x()), double(m.vertices[i].y()) - 0.9);
    if (rad > 0.14 && rad < 0.19) {
      ++kept;
      EXPECT_EQ(burns, 0.0f) << "vertex " << i;
      EXPECT_EQ(Y, 0.0f) << "vertex " << i;
    } else if (burns > 0) {
      ++burning;
      EXPECT_GT(Y, 0.0f) << "vertex " << i;
    }
  }
  EXPECT_GT(kept, 10);
  EXPECT_GT(burning, 10);
  const auto s = stats(out);
  ASSERT_EQ(s.size(), 3u);
  EXPECT_GT(s[2]["burnt_area"]["sheet"].get<double>(), 0.0);
  EXPECT_GT(s[2]["fuel_released"]["sheet"].get<double>(), 0.0);
  EXPECT_GT(s[2]["fuel_volume"].get<double>(), 0.0);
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

std::size_t countOf(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + what.size())) ++n;
  return n;
}

void expectNoTemporaries(const fs::path& dir) {
  for (const auto& entry : fs::recursive_directory_iterator(dir))
    EXPECT_EQ(entry.path().filename().string().find(".tmp."), std::string::npos) << entry.path();
}

std::size_t checkpointCount(const fs::path& dir) {
  std::size_t n = 0;
  for (const auto& entry : fs::directory_iterator(dir / "checkpoints"))
    if (entry.path().extension() == ".h5") ++n;
  return n;
}

// Corrupt checkpoints (issue 17): a truncated newest checkpoint and a bit-rotten one before it are passed
// over with a note on stderr (even with --quiet); the resume starts from the newest good one, runs the
// frames after it again and reaches the uninterrupted bake's hashes. It used to stop with exit 1.
TEST(Runner, ResumeFallsBackPastCorruptCheckpointsToTheNewestGoodOne) {
  nlohmann::json j = nlohmann::json::parse(slurp(smallPlume()));
  j["output"]["keep_checkpoints"] = 3;
  const fs::path scene = writeScene("fallback", j.dump());
  const fs::path whole = tempDir("fallback_whole"), parts = tempDir("fallback_parts");
  ASSERT_EQ(cli("run " + scene.string() + " --out " + whole.string() + " --frames 6 --quiet").code, 0);
  ASSERT_EQ(cli("run " + scene.string() + " --out " + parts.string() + " --frames 4 --quiet").code, 0);
  const fs::path ck = parts / "checkpoints";
  ASSERT_TRUE(fs::exists(ck / "state.0002.h5"));
  ASSERT_FALSE(fs::exists(ck / "state.0001.h5"));
  const std::string newest = mb::readFile(ck / "state.0004.h5");
  mb::writeFileAtomic(ck / "state.0004.h5", newest.substr(0, newest.size() / 2));
  // 16 bytes flipped in the middle of the file, where the velocity arrays' raw data lies: not an HDF5
  // format error, the stored state hash catches it.
  std::string older = mb::readFile(ck / "state.0003.h5");
  for (std::size_t i = older.size() / 2; i < older.size() / 2 + 16; ++i) older[i] = char(older[i] ^ 0x5a);
  mb::writeFileAtomic(ck / "state.0003.h5", older);
  const auto before = statsLines(parts);
  const Result r = cli("run " + scene.string() + " --out " + parts.string() + " --frames 6 --resume --quiet");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("skipping " + (ck / "state.0004.h5").string()), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("skipping " + (ck / "state.0003.h5").string()), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("hash mismatch"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("resuming from " + (ck / "state.0002.h5").string() + " (frame 2) instead of frame 4"),
            std::string::npos)
      << r.err;
  expectLinesKept(before, statsLines(parts), 2);
  const auto a = stats(whole), b = stats(parts);
  ASSERT_EQ(b.size(), 6u);
  for (int i = 0; i < 6; ++i) EXPECT_EQ(a[i]["state_hash"], b[i]["state_hash"]) << "frame " << i + 1;
  // The frames run again replaced the corrupt checkpoints, and keep_checkpoints still holds.
  EXPECT_NO_THROW(mb::readCheckpoint(ck / "state.0004.h5"));
  EXPECT_EQ(checkpointCount(parts), 3u);
}

// When no checkpoint at or before the committed frame reads back, the resume stops with exit 1 naming
// them, and leaves the folder as it was.
TEST(Runner, ResumeWithNoGoodCheckpointExitsOneAndChangesNothing) {
  const fs::path out = tempDir("no_good");
  ASSERT_EQ(cli("run " + smallPlume().string() + " --out " + out.string() + " --frames 3 --quiet").code, 0);
  const fs::path ck = out / "checkpoints";
  for (const char* name : {"state.0002.h5", "state.0003.h5"}) {
    ASSERT_TRUE(fs::exists(ck / name));
    mb::writeFileAtomic(ck / name, mb::readFile(ck / name).substr(0, 100));
  }
  const auto before = statsLines(out);
  const Result r = cli("run " + smallPlume().string() + " --out " + out.string() + " --frames 5 --resume --quiet");
  EXPECT_EQ(r.code, 1) << r.err;
  EXPECT_NE(r.err.find("cannot resume"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find((ck / "state.0003.h5").string()), std::string::npos) << r.err;
  EXPECT_NE(r.err.find((ck / "state.0002.h5").string()), std::string::npos) << r.err;
  EXPECT_EQ(slurp(out / "last_frame"), "3\n");
  EXPECT_EQ(statsLines(out), before);
  EXPECT_FALSE(fs::exists(out / "frames" / "fluid.0004.vdb"));
  EXPECT_EQ(fs::file_size(ck / "state.0003.h5"), 100u);
}

// What a full disk does to a bake, without a special mount: the command runs in a child whose files may
// not grow past `limit` bytes (RLIMIT_FSIZE), with SIGXFSZ ignored so that the first write past the limit
// fails with EFBIG ("File too large") instead of killing the process. Both are inherited through exec.
Result cliWithFileSizeLimit(const std::string& args, rlim_t limit) {
  const fs::path errFile = fs::temp_directory_path() / ("meltburn_cli_" + std::to_string(::getpid()) + ".limited.err");
  const std::string cmd = std::string(MELTBURN_CLI) + " " + args + " 2> " + errFile.string() + " > /dev/null";
  const pid_t pid = ::fork();
  if (pid == 0) {  // only async-signal-safe calls between fork and exec
    ::signal(SIGXFSZ, SIG_IGN);
    rlimit rl{};
    ::getrlimit(RLIMIT_FSIZE, &rl);
    rl.rlim_cur = limit;
    ::setrlimit(RLIMIT_FSIZE, &rl);
    ::execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status), slurp(errFile)};
}

// A frame's VDB hits the file-size limit: exit 1 naming the file, the last committed frame intact (its
// files, stats.jsonl, the marker), no temporary left; with the limit lifted, --resume reaches the
// uninterrupted bake's hashes. Before the fix the VDB writer did not see the failed write at all.
TEST(Runner, FileSizeLimitWhileWritingAFrameExitsOneNamingTheFileAndResumes) {
  // Checkpoints only where a run ends (checkpoint_every beyond the bake): the frames after the first run's
  // checkpoint write VDBs only, which grow with the plume, so the limit can fall between two of them.
  nlohmann::json j = nlohmann::json::parse(slurp(smallPlume()));
  j["output"]["checkpoint_every"] = 100;
  j["output"]["keep_checkpoints"] = 0;
  const fs::path scene = writeScene("efbig_vdb", j.dump());
  const fs::path whole = tempDir("efbig_vdb_whole"), parts = tempDir("efbig_vdb_parts");
  ASSERT_EQ(cli("run " + scene.string() + " --out " + whole.string() + " --frames 8 --quiet").code, 0);
  std::vector<std::uintmax_t> vdb(9, 0);
  for (int f = 1; f <= 8; ++f) vdb[f] = fs::file_size(whole / "frames" / mb::frameFileName("fluid", f, "vdb"));
  int k = 0;
  rlim_t limit = 0;
  for (int f = 4; f <= 8 && k == 0; ++f) {
    const std::uintmax_t largest = *std::max_element(vdb.begin() + 3, vdb.begin() + f);
    if (vdb[f] > largest + 512) {
      k = f;
      limit = rlim_t((largest + vdb[f]) / 2);
    }
  }
  ASSERT_GT(k, 0) << "the plume's VDBs did not grow";
  ASSERT_LT(fs::file_size(whole / "stats.jsonl"), limit);
  ASSERT_LT(fs::file_size(whole / "scene.json"), limit);

  ASSERT_EQ(cli("run " + scene.string() + " --out " + parts.string() + " --frames 2 --quiet").code, 0);
  const Result r = cliWithFileSizeLimit("run " + scene.string() + " --out " + parts.string() + " --frames 8 --resume --quiet", limit);
  EXPECT_EQ(r.code, 1) << r.err;
  const fs::path failed = parts / "frames" / mb::frameFileName("fluid", k, "vdb");
  EXPECT_NE(r.err.find(failed.string() + ": write"), std::string::npos) << "limit " << limit << ": " << r.err;
  EXPECT_NE(r.err.find("File too large"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("writing frame " + std::to_string(k)), std::string::npos) << r.err;
  EXPECT_EQ(slurp(parts / "last_frame"), std::to_string(k - 1) + "\n");
  EXPECT_FALSE(fs::exists(failed));
  EXPECT_EQ(statsLines(parts).size(), std::size_t(k - 1));
  const fs::path committed = parts / "frames" / mb::frameFileName("fluid", k - 1, "vdb");
  EXPECT_EQ(fs::file_size(committed), vdb[std::size_t(k - 1)]);
  EXPECT_NO_THROW(mb::readVdbInfo(committed));
  expectNoTemporaries(parts);

  const Result resumed = cli("run " + scene.string() + " --out " + parts.string() + " --frames 8 --resume --quiet");
  ASSERT_EQ(resumed.code, 0) << resumed.err;
  const auto a = stats(whole), b = stats(parts);
  ASSERT_EQ(b.size(), 8u);
  for (int i = 0; i < 8; ++i) EXPECT_EQ(a[i]["state_hash"], b[i]["state_hash"]) << "frame " << i + 1;
}

// The same for the HDF5 checkpoint: the limit lies between every other file of the bake and the
// checkpoint, so frame 3's checkpoint fails; frame 2 stays the last committed one.
TEST(Runner, FileSizeLimitWhileWritingACheckpointExitsOneNamingItAndResumes) {
  const fs::path scene = smallPlume();
  const fs::path whole = tempDir("efbig_h5_whole"), parts = tempDir("efbig_h5_parts");
  ASSERT_EQ(cli("run " + scene.string() + " --out " + whole.string() + " --frames 4 --quiet").code, 0);
  const std::uintmax_t checkpoint = fs::file_size(whole / "checkpoints" / "state.0004.h5");
  std::uintmax_t others = std::max(fs::file_size(whole / "stats.jsonl"), fs::file_size(whole / "scene.json"));
  for (int f = 1; f <= 4; ++f) others = std::max(others, fs::file_size(whole / "frames" / mb::frameFileName("fluid", f, "vdb")));
  ASSERT_LT(others + 1024, checkpoint) << "the checkpoint is expected to be the largest file";
  const rlim_t limit = rlim_t((others + checkpoint) / 2);

  ASSERT_EQ(cli("run " + scene.string() + " --out " + parts.string() + " --frames 2 --quiet").code, 0);
  const Result r = cliWithFileSizeLimit("run " + scene.string() + " --out " + parts.string() + " --frames 4 --resume --quiet", limit);
  EXPECT_EQ(r.code, 1) << r.err;
  const fs::path failed = parts / "checkpoints" / "state.0003.h5";
  EXPECT_NE(r.err.find(failed.string() + ": "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("File too large"), std::string::npos) << r.err;
  EXPECT_EQ(slurp(parts / "last_frame"), "2\n");
  EXPECT_FALSE(fs::exists(failed));
  EXPECT_EQ(statsLines(parts).size(), 2u);
  EXPECT_NO_THROW(mb::readCheckpoint(parts / "checkpoints" / "state.0002.h5"));
  expectNoTemporaries(parts);

  const Result resumed = cli("run " + scene.string() + " --out " + parts.string() + " --frames 4 --resume --quiet");
  ASSERT_EQ(resumed.code, 0) << resumed.err;
  const auto a = stats(whole), b = stats(parts);
  ASSERT_EQ(b.size(), 4u);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(a[i]["state_hash"], b[i]["state_hash"]) << "frame " << i + 1;
}

// A projection that stops at max_iterations is counted per frame in stats.jsonl and warned about once per
// frame on stderr, also with --quiet (it says the frame's velocity is not divergence free to the
// tolerance); with "unconverged": "error" the bake stops with exit 1 naming the system, frame and residual.
TEST(Runner, UnconvergedPressureSolvesAreCountedWarnedOncePerFrameOrStopTheBake) {
  nlohmann::json j = nlohmann::json::parse(slurp(smallPlume()));
  j["fluid"]["pressure"] = {{"max_iterations", 1}};
  const fs::path out = tempDir("unconverged");
  const Result r = cli("run " + writeScene("unconverged", j.dump()).string() + " --out " + out.string() + " --frames 3 --quiet");
  ASSERT_EQ(r.code, 0) << r.err;
  const auto s = stats(out);
  ASSERT_EQ(s.size(), 3u);
  for (int f = 0; f < 3; ++f) {
    EXPECT_GE(s[f]["pressure_unconverged"].get<int>(), 1) << "frame " << f + 1;
    EXPECT_LE(s[f]["pressure_unconverged"].get<int>(), s[f]["substeps"].get<int>()) << "frame " << f + 1;
    EXPECT_EQ(countOf(r.err, "warning: frame " + std::to_string(f + 1) + ":"), 1u) << r.err;
  }
  EXPECT_EQ(countOf(r.err, "warning:"), 3u) << r.err;
  EXPECT_NE(r.err.find("system 'projection'"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("max_iterations 1"), std::string::npos) << r.err;

  // The shipped settings converge: zero, and nothing on stderr.
  const fs::path fine = tempDir("converged");
  const Result ok = cli("run " + smallPlume().string() + " --out " + fine.string() + " --frames 2 --quiet");
  ASSERT_EQ(ok.code, 0) << ok.err;
  EXPECT_TRUE(ok.err.empty()) << ok.err;
  for (const auto& line : stats(fine)) EXPECT_EQ(line["pressure_unconverged"], 0);

  j["fluid"]["pressure"]["unconverged"] = "error";
  const fs::path stop = tempDir("unconverged_error");
  const Result e = cli("run " + writeScene("unconverged_error", j.dump()).string() + " --out " + stop.string() + " --frames 3 --quiet");
  EXPECT_EQ(e.code, 1) << e.err;
  EXPECT_NE(e.err.find("system 'projection', frame 1"), std::string::npos) << e.err;
  EXPECT_NE(e.err.find("relative residual"), std::string::npos) << e.err;
  EXPECT_FALSE(fs::exists(stop / "last_frame"));
}

// A scene whose estimated peak memory exceeds what the machine can give is refused before anything is
// written, with both figures (exit 2), unless forced.
TEST(Runner, SceneLargerThanTheMachinesMemoryIsRefusedUnlessForced) {
  // 640 x 1280 x 640 cells (under the validator's cap of 1.2e9): about 100 GiB, beyond this machine.
  nlohmann::json j = nlohmann::json::parse(slurp(smallPlume()));
  j["fluid"]["resolution"] = 640;
  const fs::path out = tempDir("huge_out");
  const Result r = cli("run " + writeScene("huge_scene", j.dump()).string() + " --out " + out.string() + " --quiet");
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("estimated peak memory"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("exceeds the machine's"), std::string::npos) << r.err;
  EXPECT_EQ(countOf(r.err, " MiB"), 2u) << r.err;
  EXPECT_NE(r.err.find("--force"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));

  // The same check against a limit the host gives, in process: refused with both figures, then forced.
  mb::SceneDef small = mb::loadScene(smallPlume());
  small.frames = 1;
  mb::RunOptions o;
  o.outDir = tempDir("limit_out");
  o.quiet = true;
  o.memoryLimit = std::size_t(1) << 20;
  std::ostringstream progress;
  try {
    mb::runBake(small, o, progress);
    ADD_FAILURE() << "a 1 MiB limit did not refuse the scene";
  } catch (const mb::SceneError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("exceeds the machine's 1.0 MiB (the memory limit given)"), std::string::npos) << what;
  }
  EXPECT_FALSE(fs::exists(o.outDir));
  o.force = true;
  EXPECT_EQ(mb::runBake(small, o, progress).lastFrame, 1);
  const Result forced = cli("run " + smallPlume().string() + " --out " + tempDir("forced").string() + " --frames 1 --force --quiet");
  EXPECT_EQ(forced.code, 0) << forced.err;
}

}  // namespace
