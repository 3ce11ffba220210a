#include "engine/render/plot.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <set>

#include "engine/io/atomic_file.h"

namespace fs = std::filesystem;

namespace {

// The directories bake() made, removed when the test program ends.
struct Cleanup {
  std::vector<fs::path> dirs;
  ~Cleanup() {
    for (const auto& d : dirs) fs::remove_all(d);
  }
} gCleanup;

fs::path bake(const std::string& name, const std::string& lines) {
  const fs::path d = fs::temp_directory_path() / ("mb_plot_" + std::to_string(::getpid()) + "_" + name);
  gCleanup.dirs.push_back(d);
  fs::remove_all(d);
  fs::create_directories(d);
  mb::writeFileAtomic(d / "stats.jsonl", lines);
  return d;
}

// Three frames of a melting solid in a liquid: liquid, spray and two solids' volumes; no fuel.
const char* kMelt =
    R"({"frame":1,"time":0.1,"liquid_volume":0.5,"spray_volume":0.0,"solid_volume":{"ice":0.2,"torus":0.1},"pressure_iterations":7,"system_s":{"projection":0.2,"remesh":0.1}})"
    "\n"
    R"({"frame":2,"time":0.2,"liquid_volume":0.55,"spray_volume":0.01,"solid_volume":{"ice":0.15,"torus":0.09},"pressure_iterations":8,"system_s":{"projection":0.25,"remesh":0.1}})"
    "\n"
    R"({"frame":3,"time":0.3,"liquid_volume":0.6,"spray_volume":0.02,"solid_volume":{"ice":0.1,"torus":0.08},"pressure_iterations":9,"system_s":{"projection":0.3,"remesh":0.12}})"
    "\n";

const char* kSmoke =
    R"({"frame":1,"time":0.1,"pressure_iterations":7,"system_s":{"advect_scalars":0.02,"projection":0.1}})"
    "\n"
    R"({"frame":2,"time":0.2,"pressure_iterations":7,"system_s":{"advect_scalars":0.02,"projection":0.1}})"
    "\n";

std::set<std::string> names(const mb::PlotPanel& p, int run) {
  std::set<std::string> n;
  for (const auto& s : p.series)
    if (s.run == run) n.insert(s.name);
  return n;
}

// How many pixels of exactly colour c lie in rows [y0, y1) of the picture.
int pixelsOf(const mb::RgbImage& img, mb::Rgb8 c, int y0, int y1) {
  int n = 0;
  for (int y = y0; y < y1; ++y)
    for (int x = 0; x < img.width; ++x) n += img.at(x, y) == c;
  return n;
}

TEST(StatsPlot, OneCurvePerVolumePresent) {
  const mb::StatsPlot p = mb::readStatsPlot({bake("melt", kMelt)});
  ASSERT_EQ(p.panels.size(), 3u);
  EXPECT_EQ(names(p.panels[0], 0), (std::set<std::string>{"liquid", "spray", "solid ice", "solid torus"}));
  EXPECT_EQ(p.panels[0].series.size(), 4u);
  for (const auto& s : p.panels[0].series) {
    EXPECT_EQ(s.x, (std::vector<double>{0.1, 0.2, 0.3})) << s.name;
    EXPECT_EQ(s.y.size(), 3u);
  }
  EXPECT_DOUBLE_EQ(p.panels[0].series[2].y[1], 0.15);  // "solid ice" at frame 2
  EXPECT_EQ(names(p.panels[1], 0), (std::set<std::string>{"pressure"}));
  EXPECT_TRUE(p.panels[2].stacked);
  EXPECT_EQ(names(p.panels[2], 0), (std::set<std::string>{"projection", "remesh"}));

  // Each curve is drawn: its colour appears in the volumes panel, and no fifth colour does.
  const mb::RgbImage img = mb::drawStatsPlot(p, 960, 240);
  const int header = 20;
  for (const auto& s : p.panels[0].series)
    EXPECT_GT(pixelsOf(img, mb::seriesColor(p.panels[0], s.name), header, header + 240), 100) << s.name;
  EXPECT_EQ(pixelsOf(img, mb::seriesColor(p.panels[0], "fuel"), header, header + 240),
            pixelsOf(img, mb::seriesColor(p.panels[0], "liquid"), header, header + 240));  // unknown names share the first colour
}

TEST(StatsPlot, SmokeBakeHasNoVolumeCurves) {
  const mb::StatsPlot p = mb::readStatsPlot({bake("smoke", kSmoke)});
  EXPECT_TRUE(p.panels[0].series.empty());
  EXPECT_EQ(names(p.panels[2], 0), (std::set<std::string>{"advect_scalars", "projection"}));
}

TEST(StatsPlot, SecondBakeIsOverlaid) {
  const mb::StatsPlot p = mb::readStatsPlot({bake("a", kMelt), bake("b", kSmoke)});
  ASSERT_EQ(p.runs.size(), 2u);
  EXPECT_EQ(names(p.panels[0], 1), std::set<std::string>{});
  EXPECT_EQ(names(p.panels[1], 1), (std::set<std::string>{"pressure"}));
  EXPECT_EQ(names(p.panels[2], 1), (std::set<std::string>{"advect_scalars", "projection"}));
  // "projection" keeps its colour across the two bakes.
  const mb::RgbImage img = mb::drawStatsPlot(p);
  EXPECT_GT(pixelsOf(img, mb::seriesColor(p.panels[2], "advect_scalars"), 0, img.height), 20);
}

TEST(StatsPlot, MalformedLineNamesFileAndLine) {
  const fs::path d = bake("bad", std::string(kSmoke) + "{\"frame\": 3, \n");
  try {
    mb::readStatsPlot({d});
    FAIL() << "no error";
  } catch (const mb::IoError& e) {
    EXPECT_NE(std::string(e.what()).find("stats.jsonl: line 3"), std::string::npos) << e.what();
  }
  EXPECT_THROW(mb::readStatsPlot({d / "missing"}), mb::IoError);
}

}  // namespace
