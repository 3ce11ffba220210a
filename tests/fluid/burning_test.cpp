// The burning shell's numerics (engine/fluid/burning.h): the reaction on the lattice and the fuel band.
#include "engine/fluid/burning.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numeric>

#include <tbb/global_control.h>

#include "engine/dynamics/collision.h"

namespace mb {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// Relaxation toward the air is the exact exponential over any substep, and the point ignites when its
// temperature at the start of a substep has reached the ignition temperature, not before.
TEST(ShellReaction, RelaxesExactlyAndIgnitesAtTheIgnitionTemperature) {
  ShellReactionParams p;
  p.heatTransferRate = 2.0;
  p.ignitionTemperature = 500.0;
  p.burnRate = 0.5;
  const std::vector<float> w{1.0f}, air{800.0f};
  std::vector<float> T{300.0f}, Y{0.0f};
  // T(t) = 800 - 500 exp(-2 t) reaches 500 K at t = ln(5/3) / 2 = 0.2554 s.
  const double dt = 0.01, tIgnite = std::log(5.0 / 3.0) / 2.0;
  double t = 0, lit = -1;
  for (int n = 0; n < 60; ++n) {
    const bool before = T[0] >= 500.0f;
    stepShellReaction(p, dt, w, air, T, Y);
    t += dt;
    if (Y[0] > 0 && lit < 0) {
      lit = t - dt;  // the substep that started at or above the ignition temperature
      EXPECT_TRUE(before);
    }
    EXPECT_NEAR(T[0], 800.0 - 500.0 * std::exp(-2.0 * t), 2e-3) << "t = " << t;
  }
  ASSERT_GE(lit, 0.0);
  EXPECT_NEAR(lit, tIgnite, dt + 1e-9);
}

// Y advances at the burn rate from ignition whatever the air does afterwards, completes at Ymax, goes on
// to 2 Ymax (the level set turns positive), and the consumed area counts only the part below Ymax.
TEST(ShellReaction, AnIgnitedPointBurnsToCompletionAndReleasesItsAreaOnce) {
  ShellReactionParams p;
  p.burnRate = 0.5;
  p.yMax = 2.0;
  p.ignitionTemperature = 500.0;
  const std::vector<float> w{0.25f, 0.0f}, cold{293.0f, 293.0f};
  std::vector<float> T{600.0f, 900.0f}, Y{0.0f, 0.0f};
  double consumed = 0;
  for (int n = 0; n < 1000; ++n) consumed += stepShellReaction(p, 0.01, w, cold, T, Y);
  EXPECT_FLOAT_EQ(Y[0], 4.0f) << "goes on to 2 Ymax";
  EXPECT_NEAR(consumed, 0.25, 1e-6) << "the point's whole area, once";
  EXPECT_EQ(Y[1], 0.0f) << "a point of weight 0 never burns";
  EXPECT_EQ(T[1], 900.0f) << "nor changes temperature";
  // A point without an air sample keeps its temperature; one never heated never ignites.
  std::vector<float> T2{293.0f}, Y2{0.0f};
  const std::vector<float> none{kNaN}, w1{1.0f};
  for (int n = 0; n < 100; ++n) EXPECT_EQ(stepShellReaction(p, 0.01, w1, none, T2, Y2), 0.0);
  EXPECT_EQ(T2[0], 293.0f);
  EXPECT_EQ(Y2[0], 0.0f);
}

// The dual-cell weights of a lattice sum to the rectangle's area, also when its edges fall between points.
TEST(ShellReaction, LatticeWeightsSumToTheSheetsArea) {
  for (const double half : {0.4, 0.37}) {
    std::vector<float> w;
    const double unit = 0.0125;
    const int n = int(std::ceil(2 * (half + 0.05) / unit)) + 1;
    latticeAreaWeights(n, n, unit, {-half - 0.05, -half - 0.05}, {half, 0.8 * half}, w);
    const double sum = std::accumulate(w.begin(), w.end(), 0.0);
    EXPECT_NEAR(sum, 4 * half * 0.8 * half, 1e-6) << "half " << half;
  }
}

Array3f filled(int n, float v) {
  Array3f a;
  a.resize(n, n, n, v);
  return a;
}

GridShape box(int n) {
  GridShape g;
  g.nx = g.ny = g.nz = n;
  g.dx = 1.0 / n;
  return g;
}

// The fuel band around a square of sheet: every cell within 2 dx of it is fuel with phi = d - 2 dx, the
// divergence lies exactly in the cells within 2.5 dx and integrates to the volume rate, and the band is
// the same at 1 and 2 threads.
TEST(FuelBand, SourcesTheBandsAroundTheTrianglesAndTheWholeRate) {
  const GridShape g = box(32);
  const std::vector<Vec3f> v{{0.3f, 0.3f, 0.51f}, {0.7f, 0.3f, 0.51f}, {0.7f, 0.7f, 0.51f}, {0.3f, 0.7f, 0.51f}};
  const std::vector<std::array<int, 3>> t{{0, 1, 2}, {0, 2, 3}};
  Array3f result[2];
  for (int threads = 1; threads <= 2; ++threads) {
    tbb::global_control c(tbb::global_control::max_allowed_parallelism, threads);
    Array3f phi = filled(32, 1.0f), Y = filled(32, 0.0f), div = filled(32, 0.0f), T = filled(32, 293.0f);
    FuelBandWorkspace ws;
    const double rate = 0.02;
    EXPECT_EQ(sourceFuelBand(g, v, t, 2 * g.dx, 2.5 * g.dx, rate, 506.0f, phi, Y, div, T, ws), rate);
    double integral = 0;
    int fuelCells = 0;
    for (int k = 0; k < 32; ++k)
      for (int j = 0; j < 32; ++j)
        for (int i = 0; i < 32; ++i) {
          const Vec3d x = g.cellCenter(i, j, k);
          const double d = std::min(closestPointTriangle(x, v[0].cast<double>(), v[1].cast<double>(), v[2].cast<double>()).distance,
                                    closestPointTriangle(x, v[0].cast<double>(), v[2].cast<double>(), v[3].cast<double>()).distance);
          if (d < 2 * g.dx) {
            ++fuelCells;
            EXPECT_NEAR(phi(i, j, k), d - 2 * g.dx, 1e-6);
            EXPECT_EQ(Y(i, j, k), 1.0f);
            EXPECT_EQ(T(i, j, k), 506.0f);
          } else {
            EXPECT_EQ(phi(i, j, k), 1.0f);
            EXPECT_EQ(T(i, j, k), 293.0f);
          }
          EXPECT_EQ(div(i, j, k) > 0, d < 2.5 * g.dx) << i << " " << j << " " << k;
          integral += div(i, j, k) * g.dx * g.dx * g.dx;
        }
    EXPECT_GT(fuelCells, 4 * 13 * 13) << "a slab of at least four cells under the square";
    EXPECT_NEAR(integral, rate, 1e-6 * rate);
    // The workspace is left clean: a second call over nothing adds nothing.
    Array3f div2 = filled(32, 0.0f);
    const std::vector<Vec3f> far{{5, 5, 5}, {6, 5, 5}, {5, 6, 5}};
    const std::vector<std::array<int, 3>> t1{{0, 1, 2}};
    EXPECT_EQ(sourceFuelBand(g, far, t1, 2 * g.dx, 2.5 * g.dx, rate, 506.0f, phi, Y, div2, T, ws), 0.0)
        << "a sheet outside the grid sources nothing";
    for (float q : ws.distance.data) ASSERT_TRUE(std::isinf(q));
    result[threads - 1] = div;
  }
  EXPECT_EQ(result[0].data, result[1].data);
}

}  // namespace
}  // namespace mb
