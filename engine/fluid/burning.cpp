// Burning shells: the reaction on the sheet's lattice (paper section IX) and the fuel band it sources in
// the fluid (section VII).
#include "engine/fluid/burning.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "engine/core/parallel.h"
#include "engine/dynamics/collision.h"

namespace mb {

namespace {

constexpr std::size_t kPointBlock = 4096;
constexpr float kFar = std::numeric_limits<float>::infinity();

// Length of [a - h/2, a + h/2] inside [-half, half].
double overlap(double a, double h, double half) {
  return std::max(0.0, std::min(a + 0.5 * h, half) - std::max(a - 0.5 * h, -half));
}

}  // namespace

double stepShellReaction(const ShellReactionParams& p, double dt, std::span<const float> weight,
                         std::span<const float> airT, std::span<float> temperature, std::span<float> reaction) {
  const float decay = static_cast<float>(std::exp(-p.heatTransferRate * dt));
  const float yMax = static_cast<float>(p.yMax), yEnd = 2.0f * yMax;
  const float dY = static_cast<float>(p.burnRate * dt);
  const float Tign = static_cast<float>(p.ignitionTemperature);
  const double consumed = deterministicSum(weight.size(), kPointBlock, [&](std::size_t lo, std::size_t hi) {
    double acc = 0;
    for (std::size_t i = lo; i < hi; ++i) {
      float& Y = reaction[i];
      if (weight[i] <= 0 || Y >= yEnd) continue;
      float& T = temperature[i];
      // Y > 0 is the record of ignition: an ignited point burns on whatever the air does. The test uses
      // the temperature the substep starts with, so a point lit at the ignition temperature ignites.
      const bool ignited = Y > 0 || T >= Tign;
      if (Y < yMax && std::isfinite(airT[i])) T = airT[i] + (T - airT[i]) * decay;
      if (!ignited) continue;
      const float y1 = std::min(yEnd, Y + dY);
      acc += double(weight[i]) * double(std::min(y1, yMax) - std::min(Y, yMax));
      Y = y1;
    }
    return acc;
  });
  return consumed / p.yMax;
}

void latticeAreaWeights(int nx, int ny, double unit, const std::array<double, 2>& origin,
                        const std::array<double, 2>& half, std::vector<float>& weight) {
  weight.assign(std::size_t(nx) * ny, 0.0f);
  for (int j = 0; j < ny; ++j) {
    const double wy = overlap(origin[1] + unit * j, unit, half[1]);
    for (int i = 0; i < nx; ++i)
      weight[std::size_t(j) * nx + i] = static_cast<float>(overlap(origin[0] + unit * i, unit, half[0]) * wy);
  }
}

double sourceFuelBand(const GridShape& g, std::span<const Vec3f> vertices, std::span<const std::array<int, 3>> triangles,
                      double fuelBand, double divBand, double volumeRate, float gasTemperature, Array3f& fuelPhi,
                      Array3f& fuelReaction, Array3f& divergence, Array3f& temperature, FuelBandWorkspace& ws) {
  if (triangles.empty() || g.cellCount() == 0) return 0.0;
  if (ws.distance.nx != g.nx || ws.distance.ny != g.ny || ws.distance.nz != g.nz)
    ws.distance.resize(g.nx, g.ny, g.nz, kFar);
  const double reach = std::max(fuelBand, divBand);
  // Each triangle's cell box (reach around its bounds), computed once.
  // Each triangle's bounding sphere rejects the cells in the corners of its box without the exact
  // distance (the triangles are often smaller than a cell, so each cell meets many boxes).
  struct Box { Vec3i lo, hi; Vec3d centre; double radius; };
  std::vector<Box> boxes(triangles.size());
  for (std::size_t t = 0; t < triangles.size(); ++t) {
    Vec3d lo = Vec3d::Constant(1e300), hi = Vec3d::Constant(-1e300);
    for (int c = 0; c < 3; ++c) {
      const Vec3d x = vertices[triangles[t][c]].cast<double>();
      lo = lo.cwiseMin(x);
      hi = hi.cwiseMax(x);
    }
    boxes[t].centre = Vec3d::Zero();
    for (int c = 0; c < 3; ++c) boxes[t].centre += vertices[triangles[t][c]].cast<double>() / 3.0;
    boxes[t].radius = 0;
    for (int c = 0; c < 3; ++c)
      boxes[t].radius = std::max(boxes[t].radius, (vertices[triangles[t][c]].cast<double>() - boxes[t].centre).norm());
    // Cells whose centre is within reach: centre (i + 0.5) dx from the origin.
    const Vec3d a = (lo - g.origin - Vec3d::Constant(reach)) / g.dx - Vec3d::Constant(0.5);
    const Vec3d b = (hi - g.origin + Vec3d::Constant(reach)) / g.dx - Vec3d::Constant(0.5);
    const Vec3i n(g.nx - 1, g.ny - 1, g.nz - 1);
    boxes[t].lo = a.array().ceil().cast<int>().max(0).matrix();
    boxes[t].hi = b.array().floor().cast<int>().min(n.array()).matrix();
  }
  // Slabs of z own their cells, so the minimum over triangles is written by one thread per cell.
  constexpr int kSlab = 4;
  const std::size_t slabs = std::size_t((g.nz + kSlab - 1) / kSlab);
  ws.touched.resize(slabs);
  const float rdiv = static_cast<float>(divBand), rfuel = static_cast<float>(fuelBand);
  parallelBlocks(slabs, 1, [&](std::size_t s0, std::size_t s1) {
    for (std::size_t s = s0; s < s1; ++s) {
      std::vector<std::uint32_t>& touched = ws.touched[s];
      touched.clear();
      const int k0 = int(s) * kSlab, k1 = std::min(g.nz, k0 + kSlab);
      for (std::size_t t = 0; t < triangles.size(); ++t) {
        const Box& bx = boxes[t];
        if (bx.hi.z() < k0 || bx.lo.z() >= k1 || (bx.lo.array() > bx.hi.array()).any()) continue;
        const Vec3d A = vertices[triangles[t][0]].cast<double>(), B = vertices[triangles[t][1]].cast<double>(),
                    C = vertices[triangles[t][2]].cast<double>();
        for (int k = std::max(k0, bx.lo.z()); k <= std::min(k1 - 1, bx.hi.z()); ++k)
          for (int j = bx.lo.y(); j <= bx.hi.y(); ++j)
            for (int i = bx.lo.x(); i <= bx.hi.x(); ++i) {
              const Vec3d x = g.cellCenter(i, j, k);
              if ((x - bx.centre).norm() - bx.radius >= reach) continue;
              const float d = static_cast<float>(closestPointTriangle(x, A, B, C).distance);
              if (d >= reach) continue;
              float& D = ws.distance(i, j, k);
              if (D == kFar) touched.push_back(std::uint32_t((std::size_t(k) * g.ny + j) * g.nx + i));
              D = std::min(D, d);
            }
      }
    }
  });
  std::size_t inDiv = 0;
  for (const auto& touched : ws.touched)
    for (const std::uint32_t c : touched) inDiv += ws.distance.data[c] < rdiv;
  const double cellVolume = g.dx * g.dx * g.dx;
  const float add = inDiv ? static_cast<float>(volumeRate / (double(inDiv) * cellVolume)) : 0.0f;
  parallelBlocks(slabs, 1, [&](std::size_t s0, std::size_t s1) {
    for (std::size_t s = s0; s < s1; ++s)
      for (const std::uint32_t c : ws.touched[s]) {
        float& D = ws.distance.data[c];
        if (D < rfuel) {
          fuelPhi.data[c] = std::min(fuelPhi.data[c], D - rfuel);
          fuelReaction.data[c] = 1.0f;
          temperature.data[c] = std::max(temperature.data[c], gasTemperature);
        }
        if (D < rdiv) divergence.data[c] += add;
        D = kFar;
      }
  });
  return inDiv ? volumeRate : 0.0;
}

}  // namespace mb
