#pragma once
/// \file
/// Plots of a bake's stats.jsonl (`meltburn plot OUTDIR [OUTDIR2]`): volumes against time, pressure
/// iterations against time, and seconds per frame stacked by system; a second bake is overlaid (dashed
/// lines, the right-hand bar of each frame). The data each panel draws is returned first, so tests check
/// what is drawn rather than pixels.
#include <filesystem>
#include <string>
#include <vector>

#include "engine/render/image.h"

namespace mb {

struct PlotSeries {
  std::string name;        ///< "liquid", "spray", "fuel", "solid torus", a system's name, ...
  int run = 0;             ///< which bake (0 or 1)
  std::vector<double> x, y;
};

struct PlotPanel {
  std::string title, xLabel;
  bool stacked = false;    ///< bars per frame stacked across the run's series (seconds by system)
  std::vector<PlotSeries> series;
};

struct StatsPlot {
  std::vector<std::string> runs;   ///< the bakes' directories, as given
  std::vector<PlotPanel> panels;   ///< volumes, pressure iterations, seconds per frame
};

/// Reads DIR/stats.jsonl of one or two bakes. Series exist only for fields the stats have (a smoke bake
/// has no volume series). Throws IoError naming the file and line of a malformed line or a missing file.
StatsPlot readStatsPlot(const std::vector<std::filesystem::path>& outDirs);

/// The colour a series of that name gets in every panel and run.
Rgb8 seriesColor(const PlotPanel& panel, const std::string& name);

/// Draws the panels one above the other, `width` pixels wide, `panelHeight` each.
RgbImage drawStatsPlot(const StatsPlot& plot, int width = 960, int panelHeight = 240);

}  // namespace mb
