#include "engine/render/plot.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <sstream>

#include "engine/io/atomic_file.h"
#include "engine/render/font.h"

namespace mb {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

// Series of one run, keyed by name in first-seen order.
struct SeriesSet {
  std::vector<PlotSeries> list;
  PlotSeries& get(const std::string& name, int run) {
    for (auto& s : list)
      if (s.name == name) return s;
    list.push_back({name, run, {}, {}});
    return list.back();
  }
};

void readRun(const fs::path& dir, int run, StatsPlot& plot) {
  const fs::path file = dir / "stats.jsonl";
  const std::string text = readFile(file);
  SeriesSet volumes, iterations, seconds;
  std::istringstream in(text);
  std::string line;
  int lineNo = 0;
  while (std::getline(in, line)) {
    ++lineNo;
    if (line.empty()) continue;
    const json j = json::parse(line, nullptr, false);
    if (j.is_discarded() || !j.is_object()) throw IoError(file, "line " + std::to_string(lineNo) + ": not a JSON object");
    if (!j.contains("time") || !j["time"].is_number() || !j.contains("frame") || !j["frame"].is_number())
      throw IoError(file, "line " + std::to_string(lineNo) + ": no numeric \"time\" and \"frame\"");
    const double t = j["time"].get<double>(), frame = j["frame"].get<double>();
    const auto add = [&](SeriesSet& set, const std::string& name, double x, const json& v) {
      if (!v.is_number()) return;
      PlotSeries& s = set.get(name, run);
      s.x.push_back(x);
      s.y.push_back(v.get<double>());
    };
    for (const auto& [key, name] : {std::pair{"liquid_volume", "liquid"}, {"spray_volume", "spray"}, {"fuel_volume", "fuel"}})
      if (j.contains(key)) add(volumes, name, t, j[key]);
    if (j.contains("solid_volume") && j["solid_volume"].is_object())
      for (const auto& [name, v] : j["solid_volume"].items()) add(volumes, "solid " + name, t, v);
    if (j.contains("pressure_iterations")) add(iterations, "pressure", t, j["pressure_iterations"]);
    if (j.contains("coupling_iterations")) add(iterations, "coupling", t, j["coupling_iterations"]);
    if (j.contains("system_s") && j["system_s"].is_object())
      for (const auto& [name, v] : j["system_s"].items()) add(seconds, name, frame, v);
  }
  if (plot.panels.empty()) {
    plot.panels = {{"VOLUMES (M^3)", "TIME (S)", false, {}}, {"PRESSURE ITERATIONS", "TIME (S)", false, {}},
                   {"SECONDS PER FRAME BY SYSTEM", "FRAME", true, {}}};
  }
  for (auto* set : {&volumes, &iterations, &seconds}) {
    PlotPanel& p = plot.panels[set == &volumes ? 0 : set == &iterations ? 1 : 2];
    for (auto& s : set->list) p.series.push_back(std::move(s));
  }
}

constexpr Rgb8 kPalette[] = {{31, 119, 180}, {255, 127, 14}, {44, 160, 44}, {214, 39, 40}, {148, 103, 189},
                             {140, 86, 75},  {227, 119, 194}, {127, 127, 127}, {188, 189, 34}, {23, 190, 207},
                             {0, 0, 128},    {128, 0, 0},     {0, 110, 90},   {230, 190, 0},   {90, 90, 20},
                             {255, 90, 160}};

std::string tick(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.4g", v);
  return b;
}

// A line from (x0, y0) to (x1, y1), two pixels thick; dashed draws 6 of every 10 steps.
void drawLine(RgbImage& img, double x0, double y0, double x1, double y1, Rgb8 c, bool dashed) {
  const int steps = std::max(1, int(std::ceil(std::max(std::abs(x1 - x0), std::abs(y1 - y0)))));
  for (int s = 0; s <= steps; ++s) {
    if (dashed && (s % 10) >= 6) continue;
    const double f = double(s) / steps;
    const int x = int(std::lround(x0 + f * (x1 - x0))), y = int(std::lround(y0 + f * (y1 - y0)));
    img.plot(x, y, c);
    img.plot(x, y + 1, c);
  }
}

}  // namespace

StatsPlot readStatsPlot(const std::vector<fs::path>& outDirs) {
  StatsPlot plot;
  for (std::size_t r = 0; r < outDirs.size(); ++r) {
    plot.runs.push_back(outDirs[r].string());
    readRun(outDirs[r], int(r), plot);
  }
  return plot;
}

Rgb8 seriesColor(const PlotPanel& panel, const std::string& name) {
  std::vector<std::string> names;
  for (const auto& s : panel.series)
    if (std::find(names.begin(), names.end(), s.name) == names.end()) names.push_back(s.name);
  const auto it = std::find(names.begin(), names.end(), name);
  const std::size_t i = it == names.end() ? 0 : std::size_t(it - names.begin());
  return kPalette[i % std::size(kPalette)];
}

RgbImage drawStatsPlot(const StatsPlot& plot, int width, int panelHeight) {
  RgbImage img;
  const int header = plot.runs.size() > 1 ? 34 : 20;
  img.resize(width, header + int(plot.panels.size()) * panelHeight, {255, 255, 255});
  const Rgb8 ink{30, 30, 30}, grid{225, 225, 225};
  drawText(img, 8, 6, "A (SOLID): " + (plot.runs.empty() ? std::string() : plot.runs[0]), ink);
  if (plot.runs.size() > 1) drawText(img, 8, 20, "B (DASHED, RIGHT BARS): " + plot.runs[1], ink);
  const int left = 70, right = 200, top = 22, bottom = 30;
  for (std::size_t p = 0; p < plot.panels.size(); ++p) {
    const PlotPanel& panel = plot.panels[p];
    const int oy = header + int(p) * panelHeight;
    const int x0 = left, x1 = width - right, y0 = oy + top, y1 = oy + panelHeight - bottom;
    drawText(img, x0, oy + 8, panel.title, ink);
    if (panel.series.empty()) {
      drawText(img, x0 + 10, (y0 + y1) / 2, "NOT IN THESE STATS", {150, 150, 150});
      continue;
    }
    // Ranges: x over every series; y over the values (lines) or the per-frame sums (stacked bars).
    double xmin = std::numeric_limits<double>::infinity(), xmax = -xmin, ymin = xmin, ymax = -xmin;
    std::map<std::pair<int, double>, double> stackTop;  // (run, frame) -> sum so far
    for (const auto& s : panel.series)
      for (std::size_t i = 0; i < s.x.size(); ++i) {
        xmin = std::min(xmin, s.x[i]);
        xmax = std::max(xmax, s.x[i]);
        if (panel.stacked) stackTop[{s.run, s.x[i]}] += s.y[i];
        else { ymin = std::min(ymin, s.y[i]); ymax = std::max(ymax, s.y[i]); }
      }
    if (panel.stacked) {
      ymin = 0;
      ymax = 0;
      for (auto& [k, v] : stackTop) ymax = std::max(ymax, v);
    }
    if (!(ymax > ymin)) { const double pad = std::max(std::abs(ymax) * 0.01, 1e-12); ymin -= pad; ymax += pad; }
    else if (!panel.stacked) { const double pad = 0.05 * (ymax - ymin); ymin -= pad; ymax += pad; }
    if (panel.stacked) { xmin -= 0.5; xmax += 0.5; }
    if (!(xmax > xmin)) { xmin -= 0.5; xmax += 0.5; }
    const auto X = [&](double x) { return x0 + (x - xmin) / (xmax - xmin) * (x1 - x0); };
    const auto Y = [&](double y) { return y1 - (y - ymin) / (ymax - ymin) * (y1 - y0); };
    for (int k = 0; k <= 4; ++k) {
      const int gy = int(std::lround(y0 + k * (y1 - y0) / 4.0));
      for (int x = x0; x <= x1; ++x) img.plot(x, gy, grid);
      const std::string t = tick(ymax - k * (ymax - ymin) / 4.0);
      drawText(img, x0 - 4 - textWidth(t), gy - 3, t, ink);
    }
    for (int k = 0; k <= 4; ++k) {
      double xv = xmin + k * (xmax - xmin) / 4.0;
      if (panel.stacked) xv = std::clamp(std::round(xv), xmin + 0.5, xmax - 0.5);  // frames are whole numbers
      const std::string t = tick(xv);
      drawText(img, int(X(xv)) - textWidth(t) / 2, y1 + 6, t, ink);
    }
    drawText(img, (x0 + x1) / 2 - textWidth(panel.xLabel) / 2, y1 + 17, panel.xLabel, ink);
    if (panel.stacked) {
      // Bar width from the spacing of frames; a second run's bar stands to the right of the first's.
      const double spacing = (x1 - x0) / std::max(1.0, xmax - xmin);
      const int runs = int(plot.runs.size());
      const double bw = std::max(1.0, spacing * (runs > 1 ? 0.42 : 0.8));
      std::map<std::pair<int, double>, double> base;
      for (const auto& s : panel.series) {
        const Rgb8 c = seriesColor(panel, s.name);
        for (std::size_t i = 0; i < s.x.size(); ++i) {
          double& b = base[{s.run, s.x[i]}];
          const double cx = X(s.x[i]) + (runs > 1 ? (s.run == 0 ? -0.5 : 0.5) * bw : 0.0);
          const int bx0 = int(std::lround(cx - 0.5 * bw)), bx1 = std::max(bx0, int(std::lround(cx + 0.5 * bw)) - 1);
          const int ty = int(std::lround(Y(b + s.y[i]))), by = int(std::lround(Y(b)));
          for (int y = ty; y <= by; ++y)
            for (int x = bx0; x <= bx1; ++x) img.plot(x, y, c);
          b += s.y[i];
        }
      }
    } else {
      for (const auto& s : panel.series) {
        const Rgb8 c = seriesColor(panel, s.name);
        for (std::size_t i = 1; i < s.x.size(); ++i)
          drawLine(img, X(s.x[i - 1]), Y(s.y[i - 1]), X(s.x[i]), Y(s.y[i]), c, s.run == 1);
        if (s.x.size() == 1) drawLine(img, X(s.x[0]) - 2, Y(s.y[0]), X(s.x[0]) + 2, Y(s.y[0]), c, false);
      }
    }
    // Frame of the plot area, then the legend: one entry per series name.
    for (int x = x0; x <= x1; ++x) { img.plot(x, y0, ink); img.plot(x, y1, ink); }
    for (int y = y0; y <= y1; ++y) { img.plot(x0, y, ink); img.plot(x1, y, ink); }
    std::vector<std::string> names;
    for (const auto& s : panel.series)
      if (std::find(names.begin(), names.end(), s.name) == names.end()) names.push_back(s.name);
    const int maxChars = (right - 28) / (kGlyphWidth + 1);
    for (std::size_t n = 0; n < names.size(); ++n) {
      const int ly = y0 + 2 + int(n) * 11;
      if (ly + 8 > y1) break;
      const Rgb8 c = seriesColor(panel, names[n]);
      for (int y = 0; y < 7; ++y)
        for (int x = 0; x < 12; ++x) img.plot(x1 + 10 + x, ly + y, c);
      drawText(img, x1 + 26, ly, names[n].substr(0, std::size_t(maxChars)), ink);
    }
  }
  return img;
}

}  // namespace mb
