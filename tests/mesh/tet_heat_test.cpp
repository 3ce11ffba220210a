// Heat on the solids' tetrahedral meshes (engine/mesh/tet_heat.h): exchange, conservation and the
// analytic warming of a cube held at a hot boundary.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "engine/levelset/shape.h"
#include "engine/mesh/tet_heat.h"
#include "engine/mesh/tet_mesh.h"

namespace mb {
namespace {

TetMesh cubeMesh(double a, double h0, int depth) {
  ShapeDef box;
  box.kind = ShapeKind::Box;
  box.center = Vec3d::Constant(0.5);
  box.halfExtents = Vec3d::Constant(0.5 * a);
  const BccLattice lat = bccLatticeAround(box.center - box.halfExtents, box.center + box.halfExtents, h0, depth);
  return buildTetMesh(lat, [&](const Vec3d& p) { return signedDistance(box, p); });
}

// Exchange alone is per node: backward Euler gives T' = (T + k dt T_ext) / (1 + k dt) exactly.
TEST(TetHeat, ExchangeAloneIsTheBackwardEulerRelaxationOfEachNode) {
  const TetMesh mesh = cubeMesh(0.3, 0.1, 1);
  TetHeat heat;
  assembleTetHeat(mesh, heat);
  const std::size_t n = mesh.nodeCount();
  std::vector<float> T(n), k(n), ext(n);
  for (std::size_t i = 0; i < n; ++i) {
    T[i] = 250.0f + float(i % 7);
    k[i] = (i % 3 == 0) ? 0.0f : 4.0f;
    ext[i] = 330.0f;
  }
  const std::vector<float> T0 = T;
  const double dt = 0.05;
  const TetHeatStats st = stepTetHeat(mesh, heat, 0.0, k, ext, dt, T);
  EXPECT_LE(st.iterations, 2);
  for (std::size_t i = 0; i < n; ++i)
    EXPECT_NEAR(T[i], (T0[i] + k[i] * dt * ext[i]) / (1 + k[i] * dt), 1e-3) << "node " << i;
}

// Conduction alone moves heat and makes none: sum M T stays, and the spread of T shrinks.
TEST(TetHeat, ConductionConservesTheHeatContent) {
  const TetMesh mesh = cubeMesh(0.3, 0.05, 2);
  TetHeat heat;
  assembleTetHeat(mesh, heat);
  const std::size_t n = mesh.nodeCount();
  std::vector<float> T(n);
  for (std::size_t i = 0; i < n; ++i) T[i] = mesh.nodeMaterial[i].x() < 0.5f ? 260.0f : 300.0f;
  auto content = [&] {
    double c = 0;
    for (std::size_t i = 0; i < n; ++i) c += heat.mass[i] * T[i];
    return c;
  };
  auto spread = [&] {
    double lo = 1e9, hi = -1e9;
    for (float t : T) { lo = std::min(lo, double(t)); hi = std::max(hi, double(t)); }
    return hi - lo;
  };
  const double c0 = content();
  double s = spread();
  for (int step = 0; step < 10; ++step) {
    stepTetHeat(mesh, heat, 1e-3, {}, {}, 0.5, T);
    EXPECT_NEAR(content() / c0, 1.0, 1e-6) << "step " << step;
    const double sNew = spread();
    EXPECT_LE(sNew, s + 1e-3);
    s = sNew;
  }
  EXPECT_LT(s, 0.9 * 40.0);  // it spreads (a^2 / alpha = 90 s; 5 s here)
}

// A cube of side a at T0 whose surface nodes are held at T1 (a fast exchange) warms at its centre as the
// product of three slabs: 1 - theta = (sum_n 4 (-1)^n / ((2n+1) pi) exp(-alpha (2n+1)^2 pi^2 t / a^2))^3.
// Returns the largest |T_centre - theta| once theta > 5%, over 12 s (theta reaches 0.8).
double worstCentreError(double h0, double dt) {
  const double a = 0.4, alpha = 1e-3;
  const TetMesh mesh = cubeMesh(a, h0, 2);
  TetHeat heat;
  assembleTetHeat(mesh, heat);
  const std::size_t n = mesh.nodeCount();
  std::vector<float> T(n, 0.0f), k(n, 0.0f), ext(n, 1.0f);
  std::size_t centre = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (mesh.nodePhi[i] >= 0) k[i] = 1e6f;  // on or outside the surface: held at 1
    if ((mesh.nodeMaterial[i].cast<double>() - Vec3d::Constant(0.5)).norm() <
        (mesh.nodeMaterial[centre].cast<double>() - Vec3d::Constant(0.5)).norm())
      centre = i;
  }
  double worst = 0;
  const int steps = int(std::lround(12.0 / dt));
  for (int step = 1; step <= steps; ++step) {
    stepTetHeat(mesh, heat, alpha, k, ext, dt, T);
    const double t = step * dt;
    double slab = 0;
    for (int m = 0; m < 50; ++m)
      slab += 4 * ((m % 2) ? -1.0 : 1.0) / ((2 * m + 1) * std::numbers::pi) *
              std::exp(-alpha * (2 * m + 1) * (2 * m + 1) * std::numbers::pi * std::numbers::pi * t / (a * a));
    const double exact = 1 - slab * slab * slab;
    if (exact > 0.05) worst = std::max(worst, std::abs(T[centre] - exact));
  }
  std::printf("[cube] h0 %.4f m, dt %.3f s, %zu nodes: worst |T_centre - series| %.4f\n", h0, dt, n, worst);
  return worst;
}

TEST(TetHeat, ACubeHeldHotAtItsSurfaceWarmsAtTheCentreAsTheSeriesSolution) {
  const double coarse = worstCentreError(0.1, 1.0);
  const double mid = worstCentreError(0.05, 0.5);
  const double fine = worstCentreError(0.025, 0.25);
  std::printf("[cube] error ratios %.2f, %.2f (first order in h and dt: 2)\n", coarse / mid, mid / fine);
  EXPECT_GT(coarse / mid, 1.5);
  EXPECT_GT(mid / fine, 1.5);
  EXPECT_LT(fine, 0.03);
}

}  // namespace
}  // namespace mb
