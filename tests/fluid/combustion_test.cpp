// Checks of the fire model after Nguyen, Fedkiw, Jensen 2002: the blue core burns back at the flame
// speed, the expansion source integrates to the jump condition's volume rate, and the products'
// temperature, reaction coordinate and soot stay within their physical ranges.
#include "engine/fluid/combustion.h"
#include "engine/levelset/geometry.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "engine/levelset/reinit.h"

namespace mb {
namespace {

GridShape cube(int n, double size) {
  GridShape g;
  g.nx = g.ny = g.nz = n;
  g.dx = size / n;
  return g;
}

void sphere(const GridShape& g, Array3f& phi, const Vec3d& c, double r) {
  phi.resize(g.nx, g.ny, g.nz);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) phi(i, j, k) = float((g.cellCenter(i, j, k) - c).norm() - r);
}

double radiusFromVolume(double V) { return std::cbrt(3.0 * V / (4.0 * M_PI)); }

TEST(Combustion, FuelVolumeOfASphere) {
  const GridShape g = cube(40, 1.0);
  Array3f phi;
  sphere(g, phi, Vec3d(0.5, 0.5, 0.5), 0.3);
  const double r = radiusFromVolume(levelSetVolume(g, phi));
  EXPECT_NEAR(r, 0.3, 0.05 * g.dx);
}

// u = 0: the fuel sphere recedes at the flame speed, r(t) = r0 - S t.
TEST(Combustion, QuiescentFuelSphereRecedesAtTheFlameSpeed) {
  const GridShape g = cube(48, 1.0);
  Array3f u, v, w;
  u.resize(g.nx + 1, g.ny, g.nz);
  v.resize(g.nx, g.ny + 1, g.nz);
  w.resize(g.nx, g.ny, g.nz + 1);
  FireParams p;
  p.flameSpeed = 0.5;
  const double r0 = 0.32, dt = 0.5 * g.dx / p.flameSpeed;
  for (bool withReinit : {false, true}) {
    Array3f phi, out, scratch;
    sphere(g, phi, Vec3d(0.5, 0.5, 0.5), r0);
    ReinitWorkspace rws;
    double t = 0, worst = 0;
    for (int n = 0; n < 26; ++n) {  // 13 cells of burning: r from 0.32 (15.4 dx) to 0.049 (2.4 dx)
      advectFuel(g, u, v, w, dt, AdvectionScheme::SemiLagrangian, p, phi, out, scratch);
      std::swap(phi, out);
      t += dt;
      if (withReinit && n % 4 == 3) reinitialize(g, phi, 5, rws);
      const double r = radiusFromVolume(levelSetVolume(g, phi));
      worst = std::max(worst, std::abs(r - (r0 - p.flameSpeed * t)));
    }
    std::printf("reinit %d: worst radius error %.3f dx\n", int(withReinit), worst / g.dx);
    EXPECT_LT(worst, 0.1 * g.dx);
  }
}

TEST(Combustion, ExpansionSourceIntegratesToTheJumpCondition) {
  const GridShape g = cube(48, 1.0);
  FireParams p;
  p.flameSpeed = 0.4;
  p.densityRatio = 6.0;
  for (double R : {0.15, 0.3}) {
    Array3f phi, Y, T, soot, div;
    sphere(g, phi, Vec3d(0.5, 0.5, 0.5), R);
    Y.resize(g.nx, g.ny, g.nz, 0.f);
    T.resize(g.nx, g.ny, g.nz, float(p.ambientTemperature));
    soot.resize(g.nx, g.ny, g.nz, 0.f);
    div.resize(g.nx, g.ny, g.nz, 1.f);  // added to, not overwritten: subtract the 1 below
    combust(g, 0.01, p, phi, Y, T, soot, div);
    const double total = volumeIntegral(g, div) - double(g.cellCount()) * g.dx * g.dx * g.dx;
    const double expect = (p.densityRatio - 1) * p.flameSpeed * 4 * M_PI * R * R;
    std::printf("R %.2f: expansion %.5f, expected %.5f (rel %.2e)\n", R, total, expect, total / expect - 1);
    EXPECT_NEAR(total / expect, 1.0, 0.02);
  }
}

// A burning sphere over many substeps: Y in [0,1], T in [T_amb, T_max], soot >= 0; the curve reaches
// T_max and soot is made, and cells the front passed long ago have cooled.
TEST(Combustion, ProductsStayInPhysicalRanges) {
  const GridShape g = cube(32, 1.0);
  Array3f u, v, w;
  u.resize(g.nx + 1, g.ny, g.nz);
  v.resize(g.nx, g.ny + 1, g.nz);
  w.resize(g.nx, g.ny, g.nz + 1);
  FireParams p;
  p.flameSpeed = 1.0;
  p.reactionRate = 4.0;
  Array3f phi, out, scratch, Y, T, soot, div;
  sphere(g, phi, Vec3d(0.5, 0.5, 0.5), 0.35);
  Y.resize(g.nx, g.ny, g.nz, 0.f);
  T.resize(g.nx, g.ny, g.nz, float(p.ambientTemperature));
  soot.resize(g.nx, g.ny, g.nz, 0.f);
  div.resize(g.nx, g.ny, g.nz, 0.f);
  const double dt = 0.5 * g.dx / p.flameSpeed;
  float Tpeak = 0;
  for (int n = 0; n < 30; ++n) {
    advectFuel(g, u, v, w, dt, AdvectionScheme::MacCormack, p, phi, out, scratch);
    std::swap(phi, out);
    std::fill(div.data.begin(), div.data.end(), 0.f);
    combust(g, dt, p, phi, Y, T, soot, div);
    for (std::size_t q = 0; q < T.size(); ++q) {
      ASSERT_GE(Y.data[q], 0.f);
      ASSERT_LE(Y.data[q], 1.f);
      ASSERT_GE(T.data[q], float(p.ambientTemperature));
      ASSERT_LE(T.data[q], float(p.maxTemperature));
      ASSERT_GE(soot.data[q], 0.f);
      ASSERT_GE(div.data[q], 0.f);
      if (phi.data[q] <= 0) { ASSERT_EQ(Y.data[q], 1.f); }
    }
    Tpeak = std::max(Tpeak, *std::max_element(T.data.begin(), T.data.end()));
  }
  // The curve peaks at T_max when Y crosses coolingStartY; the stored value has cooled for the rest of
  // that substep (at most c_T dt = 47 K here).
  EXPECT_GT(Tpeak, p.maxTemperature - p.coolingConstant * dt);
  EXPECT_GT(*std::max_element(soot.data.begin(), soot.data.end()), 0.5);
  // The outermost burnt shell (burnt at the start, ~0.4 s ago) has cooled below its peak.
  const int i = int(0.5 / g.dx + 0.33 / g.dx);
  EXPECT_LT(T(i, g.ny / 2, g.nz / 2), p.maxTemperature - 100);
  EXPECT_GT(T(i, g.ny / 2, g.nz / 2), p.ambientTemperature + 100);
}

// The cooling law is integrated exactly: one big step equals many small ones and the analytic curve.
TEST(Combustion, RadiativeCoolingFollowsTheAnalyticCurve) {
  const GridShape g = cube(2, 0.1);
  FireParams p;
  p.densityRatio = 1.0;
  Array3f phi, Y, T, soot, div;
  phi.resize(2, 2, 2, 1.f);  // all products
  div.resize(2, 2, 2, 0.f);
  soot.resize(2, 2, 2, 0.f);
  auto run = [&](int steps, double total) {
    Y.resize(2, 2, 2, 0.f);
    T.resize(2, 2, 2, float(p.maxTemperature));
    for (int n = 0; n < steps; ++n) combust(g, total / steps, p, phi, Y, T, soot, div);
    return double(T(0, 0, 0));
  };
  const double t = 0.5, span = p.maxTemperature - p.ambientTemperature;
  const double analytic = p.ambientTemperature + span / std::cbrt(1 + 3 * (p.coolingConstant / span) * t);
  EXPECT_NEAR(run(1, t), analytic, 1e-3 * span);
  EXPECT_NEAR(run(50, t), analytic, 1e-3 * span);
}

TEST(Combustion, BitIdenticalAtOneAndTwoThreads) {
  const GridShape g = cube(24, 1.0);
  Array3f u, v, w;
  u.resize(g.nx + 1, g.ny, g.nz, 0.2f);
  v.resize(g.nx, g.ny + 1, g.nz, 0.5f);
  w.resize(g.nx, g.ny, g.nz + 1, -0.1f);
  FireParams p;
  Array3f phi0;
  sphere(g, phi0, Vec3d(0.45, 0.5, 0.55), 0.3);
  Array3f res[2], div[2];
  double vol[2];
  for (int t = 0; t < 2; ++t) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(t + 1));
    Array3f scratch, Y, T, soot;
    Y.resize(g.nx, g.ny, g.nz, 0.f);
    T.resize(g.nx, g.ny, g.nz, 300.f);
    soot.resize(g.nx, g.ny, g.nz, 0.f);
    div[t].resize(g.nx, g.ny, g.nz, 0.f);
    advectFuel(g, u, v, w, 0.02, AdvectionScheme::MacCormack, p, phi0, res[t], scratch);
    combust(g, 0.02, p, res[t], Y, T, soot, div[t]);
    vol[t] = levelSetVolume(g, res[t]) + volumeIntegral(g, div[t]);
  }
  EXPECT_EQ(0, std::memcmp(res[0].ptr(), res[1].ptr(), res[0].size() * sizeof(float)));
  EXPECT_EQ(0, std::memcmp(div[0].ptr(), div[1].ptr(), div[0].size() * sizeof(float)));
  EXPECT_EQ(vol[0], vol[1]);
}

}  // namespace
}  // namespace mb
