// Checks of the node-based intermediate velocity (paper section VIII) and its forces: invariants
// (uniform and zero fields), stratified rest, the sign of buoyancy, and vorticity confinement.
#include "engine/fluid/velocity.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>

namespace mb {
namespace {

struct Mac {
  Array3f u, v, w;
  explicit Mac(const GridShape& g) {
    u.resize(g.nx + 1, g.ny, g.nz);
    v.resize(g.nx, g.ny + 1, g.nz);
    w.resize(g.nx, g.ny, g.nz + 1);
  }
};

GridShape box(int nx, int ny, int nz, double dx) {
  GridShape g;
  g.nx = nx; g.ny = ny; g.nz = nz; g.dx = dx;
  return g;
}

DomainBoundary allOf(BoundaryKind k) { return {k, k, k, k, k, k}; }

const AdvectionScheme kSchemes[] = {AdvectionScheme::SemiLagrangian, AdvectionScheme::MacCormack};

TEST(Velocity, UniformStaysUniformExactly) {
  const GridShape g = box(12, 10, 9, 0.1);
  for (AdvectionScheme s : kSchemes) {
    Mac m(g);
    std::fill(m.u.data.begin(), m.u.data.end(), 0.3f);
    std::fill(m.v.data.begin(), m.v.data.end(), -0.2f);
    std::fill(m.w.data.begin(), m.w.data.end(), 0.1f);
    VelocityForces f;
    f.vorticityEpsilon = 0.5;  // no vorticity: must add nothing
    NodeVelocityWorkspace ws;
    for (int n = 0; n < 3; ++n) intermediateVelocity(g, allOf(BoundaryKind::Open), 0.05, s, f, m.u, m.v, m.w, ws);
    for (float x : m.u.data) ASSERT_EQ(x, 0.3f);
    for (float x : m.v.data) ASSERT_EQ(x, -0.2f);
    for (float x : m.w.data) ASSERT_EQ(x, 0.1f);
  }
}

// A tangential (-1)^j mode of the x-velocity, u = U0 + a (-1)^j, riding on a uniform upward flow V0: the
// node average cannot see it (N u = U0) and it is divergence free, so only the faces' own advection moves
// it. The exact solution translates it with the flow: after one step of exactly one cell (V0 dt = dx) it
// has flipped sign; at half a cell the semi-Lagrangian interpolation removes it entirely. Adding only
// the node change to the faces left it frozen at +a (error 2a after the one-cell step).
TEST(Velocity, FaceModesTheNodesCannotSeeMoveWithTheFlow) {
  const GridShape g = box(16, 16, 4, 1.0 / 16);
  const float U0 = 0.2f, a = 0.05f, V0 = 1.0f;
  for (double cells : {1.0, 0.5}) {
    Mac m(g);
    for (int k = 0; k < g.nz; ++k)
      for (int j = 0; j < g.ny; ++j)
        for (int i = 0; i <= g.nx; ++i) m.u(i, j, k) = U0 + (j % 2 ? -a : a);
    std::fill(m.v.data.begin(), m.v.data.end(), V0);
    VelocityForces f;
    NodeVelocityWorkspace ws;
    intermediateVelocity(g, allOf(BoundaryKind::Open), cells * g.dx / V0, AdvectionScheme::SemiLagrangian, f, m.u,
                         m.v, m.w, ws);
    double err = 0;
    for (int k = 0; k < g.nz; ++k)
      for (int j = 3; j < g.ny - 3; ++j)  // away from the open sides, where nothing flows in with the mode
        for (int i = 3; i <= g.nx - 3; ++i) {
          const double exact = cells == 1.0 ? U0 - (j % 2 ? -a : a) : U0;
          err = std::max(err, std::abs(m.u(i, j, k) - exact));
        }
    std::printf("(-1)^j mode after %.1f cell of flow: max error %.3g of amplitude %.3g\n", cells, err, double(a));
    EXPECT_LT(err, 1e-4 * a);
  }
}

TEST(Velocity, ZeroStaysZero) {
  const GridShape g = box(10, 12, 8, 0.1);
  Array3f T, rho;
  T.resize(g.nx, g.ny, g.nz, 293.15f);  // at ambient: no buoyancy
  rho.resize(g.nx, g.ny, g.nz, 0.f);
  for (AdvectionScheme s : kSchemes) {
    Mac m(g);
    VelocityForces f;
    f.temperature = &T;
    f.density = &rho;
    f.buoyancyAlpha = 0.5;
    f.buoyancyBeta = 0.1;
    f.vorticityEpsilon = 0.3;
    NodeVelocityWorkspace ws;
    intermediateVelocity(g, allOf(BoundaryKind::Wall), 0.05, s, f, m.u, m.v, m.w, ws);
    for (const Array3f* a : {&m.u, &m.v, &m.w})
      for (float x : a->data) ASSERT_EQ(x, 0.f);
  }
}

// T depends on height only and u = 0: u* must be vertical and depend on height only (the projection can
// then balance it by a hydrostatic pressure: stratified rest). Interior faces get exactly
// dt * beta * (T(face height) - T_amb) because T is linear in y.
TEST(Velocity, StratifiedTemperatureGivesHeightOnlyVerticalForce) {
  const GridShape g = box(9, 14, 7, 0.1);
  Array3f T;
  T.resize(g.nx, g.ny, g.nz);
  const double Tamb = 300, grad = 40;  // K per m
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) T(i, j, k) = float(Tamb + grad * (g.cellCenter(i, j, k).y() - 0.3));
  Mac m(g);
  VelocityForces f;
  f.temperature = &T;
  f.buoyancyBeta = 0.2;
  f.ambientTemperature = Tamb;
  f.vorticityEpsilon = 0.4;  // no vorticity at rest: must stay out of the way
  const double dt = 0.05;
  NodeVelocityWorkspace ws;
  intermediateVelocity(g, allOf(BoundaryKind::Wall), dt, AdvectionScheme::SemiLagrangian, f, m.u, m.v, m.w, ws);
  for (float x : m.u.data) ASSERT_EQ(x, 0.f);
  for (float x : m.w.data) ASSERT_EQ(x, 0.f);
  for (int k = 0; k < g.nz; ++k)
    for (int i = 0; i < g.nx; ++i) {
      EXPECT_EQ(m.v(i, 0, k), 0.f);  // wall faces untouched
      EXPECT_EQ(m.v(i, g.ny, k), 0.f);
      for (int j = 1; j < g.ny; ++j) {
        ASSERT_EQ(m.v(i, j, k), m.v(0, j, 0)) << "face (" << i << "," << j << "," << k << ")";
        const double expect = dt * f.buoyancyBeta * grad * (j * g.dx - 0.3);
        EXPECT_NEAR(m.v(i, j, k), expect, 1e-5);
      }
    }
}

// A temperature blob of amplitude dT in a closed box, one step of dt = 0.05 from rest. Returns the vertical
// impulse per unit volume, sum of the vertical faces' velocity change over the cell count, and in
// `expected` what FSJ 2001 eq. 8 gives for it: dt beta mean(T - T_amb) over the cells (the force's volume
// integral over the box's volume; the blob is zero at the walls to 1e-5, and the cell -> node -> face
// averaging moves the force around without changing its sum). `meanOther` is the same for the other
// two directions, which must stay zero.
double meanVerticalForce(double dT, const Vec3d& gravity, double* meanOther, double* expected = nullptr) {
  const GridShape g = box(16, 16, 16, 1.0 / 16);
  Array3f T;
  T.resize(g.nx, g.ny, g.nz);
  const Vec3d c(0.5, 0.5, 0.5);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i)
        T(i, j, k) = float(300 + dT * std::exp(-(g.cellCenter(i, j, k) - c).squaredNorm() / 0.02));
  Mac m(g);
  VelocityForces f;
  f.temperature = &T;
  f.buoyancyBeta = 0.15;
  f.ambientTemperature = 300;
  f.gravity = gravity;
  const double dt = 0.05;
  NodeVelocityWorkspace ws;
  intermediateVelocity(g, allOf(BoundaryKind::Wall), dt, AdvectionScheme::SemiLagrangian, f, m.u, m.v, m.w, ws);
  const double cells = double(T.size());
  auto perCell = [&](const Array3f& a) {
    double s = 0;
    for (float x : a.data) s += x;
    return s / cells;
  };
  if (expected) {
    double s = 0;
    for (float x : T.data) s += double(x) - 300.0;
    *expected = dt * f.buoyancyBeta * s / cells;
  }
  const bool zUp = gravity.z() != 0;
  if (meanOther) *meanOther = std::abs(perCell(m.u)) + std::abs(zUp ? perCell(m.v) : perCell(m.w));
  return zUp ? perCell(m.w) : perCell(m.v);
}

TEST(Velocity, HotBlobRisesColdBlobSinks) {
  double other = 0, expected = 0;
  const double hot = meanVerticalForce(500, Vec3d(0, -9.81, 0), &other, &expected);
  std::printf("[buoyancy] hot blob: impulse per volume %.6e m/s, dt beta mean(T - T_amb) %.6e (ratio %.6f)\n", hot,
              expected, hot / expected);
  EXPECT_GT(expected, 1e-4);
  EXPECT_NEAR(hot / expected, 1.0, 0.01);
  EXPECT_LT(other, 1e-6 * hot);
  const double cold = meanVerticalForce(-100, Vec3d(0, -9.81, 0), &other, &expected);
  std::printf("[buoyancy] cold blob: %.6e m/s, expected %.6e (ratio %.6f)\n", cold, expected, cold / expected);
  EXPECT_LT(expected, -1e-5);
  EXPECT_NEAR(cold / expected, 1.0, 0.01);
  EXPECT_LT(other, -1e-6 * cold);
  // `up` follows gravity: with g along -z the blob accelerates along +z.
  const double hotZ = meanVerticalForce(500, Vec3d(0, 0, -3.0), &other);
  EXPECT_NEAR(hotZ, hot, 1e-6 * hot);
  EXPECT_LT(other, 1e-6 * hot);
}

TEST(Velocity, DensityPullsDownAndGravityIsAddedOnlyWhenAsked) {
  const GridShape g = box(8, 8, 8, 0.1);
  Array3f rho;
  rho.resize(g.nx, g.ny, g.nz, 2.f);
  VelocityForces f;
  f.density = &rho;
  f.buoyancyAlpha = 0.25;
  const double dt = 0.1;
  Mac m(g);
  NodeVelocityWorkspace ws;
  intermediateVelocity(g, allOf(BoundaryKind::Open), dt, AdvectionScheme::SemiLagrangian, f, m.u, m.v, m.w, ws);
  for (float x : m.v.data) ASSERT_NEAR(x, -dt * 0.25 * 2.0, 1e-7);
  f.density = nullptr;
  f.applyGravity = true;
  Mac m2(g);
  intermediateVelocity(g, allOf(BoundaryKind::Open), dt, AdvectionScheme::SemiLagrangian, f, m2.u, m2.v, m2.w, ws);
  for (float x : m2.v.data) ASSERT_NEAR(x, -dt * 9.81, 1e-6);
  for (float x : m2.u.data) ASSERT_EQ(x, 0.f);
}

// A Lamb-Oseen vortex tube along z, sampled on the faces.
void lambOseen(const GridShape& g, Mac& m, double sigma, double gamma) {
  const double cx = 0.5 * g.nx * g.dx, cy = 0.5 * g.ny * g.dx;
  auto uth = [&](double x, double y, double& ux, double& uy) {
    const double dx = x - cx, dy = y - cy, r2 = dx * dx + dy * dy;
    const double s = r2 > 0 ? gamma / (2 * M_PI * r2) * (1 - std::exp(-r2 / (sigma * sigma))) : 0.0;
    ux = -s * dy;
    uy = s * dx;
  };
  double ux, uy;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i <= g.nx; ++i) { uth(i * g.dx, (j + 0.5) * g.dx, ux, uy); m.u(i, j, k) = float(ux); }
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j <= g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) { uth((i + 0.5) * g.dx, j * g.dx, ux, uy); m.v(i, j, k) = float(uy); }
}

double peakVorticity(const GridShape& g, const Mac& m) {
  Array3f nu, nv, nw, om;
  averageFacesToNodes(g, m.u, m.v, m.w, nu, nv, nw);
  nodeVorticityMagnitude(g, nu, nv, nw, om);
  return *std::max_element(om.data.begin(), om.data.end());
}

double coreKineticEnergy(const GridShape& g, const Mac& m, double radius) {
  const double cx = 0.5 * g.nx * g.dx, cy = 0.5 * g.ny * g.dx;
  double e = 0;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double x = (i + 0.5) * g.dx - cx, y = (j + 0.5) * g.dx - cy;
        if (x * x + y * y > radius * radius) continue;
        const double a = 0.5 * (m.u(i, j, k) + m.u(i + 1, j, k)), b = 0.5 * (m.v(i, j, k) + m.v(i, j + 1, k));
        e += 0.5 * (a * a + b * b);
      }
  return e;
}

TEST(Velocity, VorticityConfinementStrengthensAVortexTube) {
  const GridShape g = box(40, 40, 4, 1.0 / 40);
  const double sigma = 4 * g.dx;
  double peak[2], ke[2];
  Mac init(g);
  lambOseen(g, init, sigma, 0.2);
  const double peak0 = peakVorticity(g, init), ke0 = coreKineticEnergy(g, init, 2 * sigma);
  for (int e = 0; e < 2; ++e) {
    Mac m = init;
    VelocityForces f;
    f.vorticityEpsilon = e ? 0.5 : 0.0;
    NodeVelocityWorkspace ws;
    for (int n = 0; n < 5; ++n)
      intermediateVelocity(g, allOf(BoundaryKind::Open), 0.01, AdvectionScheme::SemiLagrangian, f, m.u, m.v, m.w, ws);
    peak[e] = peakVorticity(g, m);
    ke[e] = coreKineticEnergy(g, m, 2 * sigma);
  }
  std::printf("peak |omega|: initial %.4f, eps=0 %.4f, eps=0.5 %.4f; core KE: %.5f %.5f %.5f\n", peak0, peak[0],
              peak[1], ke0, ke[0], ke[1]);
  EXPECT_LT(peak[0], peak0);          // semi-Lagrangian dissipates
  EXPECT_GT(peak[1], peak[0] * 1.01);  // confinement gives some back
  EXPECT_GT(ke[1], ke[0] * 1.005);
}

// |omega| constant (solid rotation) or zero (uniform flow): N is undefined, the force must vanish.
TEST(Velocity, ConfinementVanishesWhereVorticityMagnitudeIsConstant) {
  const GridShape g = box(24, 24, 6, 0.05);
  const double Om = 2.0;
  const double cx = 0.5 * g.nx * g.dx, cy = 0.5 * g.ny * g.dx;
  Mac m(g);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i <= g.nx; ++i) m.u(i, j, k) = float(-Om * ((j + 0.5) * g.dx - cy));
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j <= g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) m.v(i, j, k) = float(Om * ((i + 0.5) * g.dx - cx));
  Array3f nu, nv, nw, om, fu, fv, fw;
  averageFacesToNodes(g, m.u, m.v, m.w, nu, nv, nw);
  nodeVorticityMagnitude(g, nu, nv, nw, om);
  for (Array3f* a : {&fu, &fv, &fw}) a->resize(nu.nx, nu.ny, nu.nz, 0.f);
  const double eps = 1.0, dt = 1.0;
  addVorticityConfinementAtNodes(g, dt, eps, nu, nv, nw, om, fu, fv, fw);
  // The scale a real vortex of this strength would get: dt eps dx |omega|.
  const double scale = dt * eps * g.dx * 2 * Om;
  double maxF = 0;
  for (int k = 0; k < nu.nz; ++k)
    for (int j = 3; j < nu.ny - 3; ++j)  // node averages are one-sided on the domain edge
      for (int i = 3; i < nu.nx - 3; ++i) {
        ASSERT_TRUE(std::isfinite(fu(i, j, k)) && std::isfinite(fv(i, j, k)) && std::isfinite(fw(i, j, k)));
        maxF = std::max({maxF, std::abs(double(fu(i, j, k))), std::abs(double(fv(i, j, k))),
                         std::abs(double(fw(i, j, k)))});
      }
  EXPECT_NEAR(om(12, 12, 3), 2 * Om, 1e-4);
  EXPECT_LT(maxF, 1e-3 * scale);
  for (float x : fu.data) ASSERT_TRUE(std::isfinite(x));
}

TEST(Velocity, BitIdenticalAtOneAndTwoThreads) {
  const GridShape g = box(24, 20, 18, 0.05);
  Mac init(g);
  lambOseen(g, init, 0.15, 0.3);
  for (std::size_t n = 0; n < init.w.size(); ++n) init.w.data[n] = float(0.1 * std::sin(0.01 * double(n)));
  Array3f T;
  T.resize(g.nx, g.ny, g.nz);
  for (std::size_t n = 0; n < T.size(); ++n) T.data[n] = float(300 + 50 * std::cos(0.003 * double(n)));
  for (AdvectionScheme s : kSchemes) {
    Mac out[2] = {init, init};
    for (int t = 0; t < 2; ++t) {
      tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(t + 1));
      VelocityForces f;
      f.temperature = &T;
      f.buoyancyBeta = 0.1;
      f.ambientTemperature = 300;
      f.vorticityEpsilon = 0.3;
      NodeVelocityWorkspace ws;
      intermediateVelocity(g, allOf(BoundaryKind::Wall), 0.02, s, f, out[t].u, out[t].v, out[t].w, ws);
    }
    EXPECT_EQ(0, std::memcmp(out[0].u.ptr(), out[1].u.ptr(), out[0].u.size() * sizeof(float)));
    EXPECT_EQ(0, std::memcmp(out[0].v.ptr(), out[1].v.ptr(), out[0].v.size() * sizeof(float)));
    EXPECT_EQ(0, std::memcmp(out[0].w.ptr(), out[1].w.ptr(), out[0].w.size() * sizeof(float)));
  }
}

}  // namespace
}  // namespace mb
