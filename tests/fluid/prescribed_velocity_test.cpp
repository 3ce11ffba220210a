// Checks of the prescribed validation velocity fields: the closed-form values at sample points (the
// formulas of LeVeque 1996 / Enright et al. 2002 section 5, and their stream function / vector potential),
// the MAC face values against the exact field (second order), the discrete divergence (float rounding
// only), and the time reversal that makes the interface come back after one period.
#include "engine/fluid/prescribed_velocity.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <numbers>

#include "engine/grid/interpolate.h"

namespace mb {
namespace {

constexpr double kPi = std::numbers::pi;

TEST(PrescribedVelocity, ClosedFormsAtSamplePoints) {
  // Single vortex at (0.25, 0.125): u = -sin^2(pi/4) sin(pi/4) = -0.5 * sqrt(2)/2, v = sin^2(pi/8) sin(pi/2).
  const Vec3d a = singleVortexVelocity(Vec3d(0.25, 0.125, 0.7), 0.0, 8.0);
  EXPECT_NEAR(a.x(), -0.5 * std::sqrt(0.5), 1e-15);
  EXPECT_NEAR(a.y(), std::pow(std::sin(kPi / 8), 2), 1e-15);
  EXPECT_EQ(a.z(), 0.0);
  // cos(pi t / T): a quarter of the speed... at t = T/3 the factor is 1/2; at t = T/2 the flow stops.
  EXPECT_NEAR(singleVortexVelocity(Vec3d(0.25, 0.125, 0), 8.0 / 3, 8.0).x(), 0.5 * a.x(), 1e-15);
  EXPECT_NEAR(singleVortexVelocity(Vec3d(0.25, 0.125, 0), 4.0, 8.0).norm(), 0.0, 1e-15);
  // Deformation at (0.25, 0.125, 0.375): u = 2 sin^2(pi/4) sin(pi/4) sin(3pi/4) = 2 * 0.5 * 0.5 = 0.5.
  const Vec3d d = deformationVelocity(Vec3d(0.25, 0.125, 0.375), 0.0, 3.0);
  EXPECT_NEAR(d.x(), 0.5, 1e-15);
  EXPECT_NEAR(d.y(), -1.0 * std::pow(std::sin(kPi / 8), 2) * std::sin(0.75 * kPi), 1e-15);
  EXPECT_NEAR(d.z(), -1.0 * std::sin(kPi / 4) * std::pow(std::sin(0.375 * kPi), 2), 1e-15);
  // The field vanishes on the walls of the unit box (nothing leaves it).
  EXPECT_NEAR(deformationVelocity(Vec3d(0.0, 0.3, 0.6), 0.0, 3.0).x(), 0.0, 1e-15);
  EXPECT_NEAR(deformationVelocity(Vec3d(0.4, 1.0, 0.6), 0.0, 3.0).y(), 0.0, 1e-15);
  // Rigid rotation about z through (1, 2, 0) at 3 rad/s: (x - c) = (1, 0, 5) -> omega x r = (0, 3, 0).
  const Vec3d r = rigidRotationVelocity(Vec3d(1, 2, 0), Vec3d(0, 0, 3), Vec3d(2, 2, 5));
  EXPECT_NEAR((r - Vec3d(0, 3, 0)).norm(), 0.0, 1e-15);
}

// The analytic divergence of the exact fields is zero: a central difference of the closed forms at
// random points must be small (O(h^2)), which checks the formulas are the divergence-free ones.
TEST(PrescribedVelocity, ClosedFormsAreDivergenceFree) {
  const double h = 1e-4;
  for (int s = 0; s < 20; ++s) {
    const Vec3d q(0.05 + 0.9 * std::fmod(0.618 * s, 1.0), 0.05 + 0.9 * std::fmod(0.414 * s + 0.3, 1.0),
                  0.05 + 0.9 * std::fmod(0.732 * s + 0.1, 1.0));
    auto div = [&](auto f) {
      return (f(q + Vec3d(h, 0, 0)).x() - f(q - Vec3d(h, 0, 0)).x() + f(q + Vec3d(0, h, 0)).y() -
              f(q - Vec3d(0, h, 0)).y() + f(q + Vec3d(0, 0, h)).z() - f(q - Vec3d(0, 0, h)).z()) /
             (2 * h);
    };
    EXPECT_NEAR(div([](const Vec3d& x) { return singleVortexVelocity(x, 0.3, 8.0); }), 0.0, 1e-6);
    EXPECT_NEAR(div([](const Vec3d& x) { return deformationVelocity(x, 0.4, 3.0); }), 0.0, 1e-6);
  }
}

struct MacCheck {
  double maxError = 0, maxSpeed = 0, maxDiv = 0;
};

/// Face values against the exact field at the face centres (world velocity = L x unit velocity).
template <class Exact>
MacCheck checkMac(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, const Exact& exact) {
  MacCheck m;
  const double L = g.dx * g.nx;
  // Returns a Vec3d, not auto: L * exact(...) is an Eigen expression that refers to exact's temporary result,
  // which dies at the end of the return (ASan: stack-use-after-scope in every test below).
  auto at = [&](const Vec3d& x) -> Vec3d { return L * exact((x - g.origin) / L); };
  auto upd = [&](double num, double ex) {
    m.maxError = std::max(m.maxError, std::abs(num - ex));
    m.maxSpeed = std::max(m.maxSpeed, std::abs(ex));
  };
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i <= g.nx; ++i) upd(u(i, j, k), at(g.origin + g.dx * Vec3d(i, j + 0.5, k + 0.5)).x());
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j <= g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) upd(v(i, j, k), at(g.origin + g.dx * Vec3d(i + 0.5, j, k + 0.5)).y());
  for (int k = 0; k <= g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) upd(w(i, j, k), at(g.origin + g.dx * Vec3d(i + 0.5, j + 0.5, k)).z());
  m.maxDiv = maxMacDivergence(g, u, v, w);
  return m;
}

GridShape cube(int n, double L, const Vec3d& origin) {
  GridShape g;
  g.nx = g.ny = g.nz = n;
  g.dx = L / n;
  g.origin = origin;
  return g;
}

TEST(PrescribedVelocity, DeformationFacesSecondOrderAndDiscretelyDivergenceFree) {
  const double T = 3.0, t = 0.45;
  double err[2];
  for (int r = 0; r < 2; ++r) {
    const GridShape g = cube(r == 0 ? 24 : 48, 2.0, Vec3d(-1, 0.5, 3));
    Array3f u, v, w;
    fillDeformation(g, t, T, u, v, w);
    const MacCheck m = checkMac(g, u, v, w, [&](const Vec3d& q) -> Vec3d { return deformationVelocity(q, t, T); });
    err[r] = m.maxError;
    std::printf("[deformation] n=%d: max face error %.3e (max speed %.3f), max |div| %.3e 1/s (speed/dx %.1f)\n",
                g.nx, m.maxError, m.maxSpeed, m.maxDiv, m.maxSpeed / g.dx);
    // Float rounding only: a few ulps of the speed per cell.
    EXPECT_LT(m.maxDiv, 1e-5 * m.maxSpeed / g.dx);
  }
  // Midpoint-rule edges: second order (error ratio near 4 when halving dx).
  EXPECT_GT(err[0] / err[1], 3.5);
}

TEST(PrescribedVelocity, SingleVortexFacesAreFaceAveragesAndDivergenceFree) {
  const double T = 8.0, t = 1.0;
  GridShape g = cube(64, 1.0, Vec3d::Zero());
  g.nz = 2;
  Array3f u, v, w;
  fillSingleVortex(g, t, T, u, v, w);
  const MacCheck m = checkMac(g, u, v, w, [&](const Vec3d& q) -> Vec3d { return singleVortexVelocity(q, t, T); });
  std::printf("[single vortex] max face error %.3e (face average vs centre value), max |div| %.3e 1/s\n", m.maxError,
              m.maxDiv);
  EXPECT_LT(m.maxDiv, 1e-5 * m.maxSpeed / g.dx);
  // Face average vs face-centre value differ by O(dx^2): (dx^2 / 24) |u_yy| <= (dx^2/24) 4 pi^2 c.
  EXPECT_LT(m.maxError, g.dx * g.dx / 24 * 4 * kPi * kPi * 1.05);
  // The exact average over the face of u (which depends on x and y only): integrate in y numerically.
  const int i = 13, j = 40;
  double avg = 0;
  const int nq = 2000;
  for (int q = 0; q < nq; ++q)
    avg += singleVortexVelocity(Vec3d(i * g.dx, (j + (q + 0.5) / nq) * g.dx, 0), t, T).x() / nq;
  EXPECT_NEAR(u(i, j, 0), avg, 2e-6);
  // Reversal: the field at T - t is minus the field at t.
  Array3f u2, v2, w2;
  fillSingleVortex(g, T - t, T, u2, v2, w2);
  for (std::size_t f = 0; f < u.size(); ++f) ASSERT_NEAR(u2.data[f], -u.data[f], 1e-6);
  for (std::size_t f = 0; f < v.size(); ++f) ASSERT_NEAR(v2.data[f], -v.data[f], 1e-6);
  for (float x : w.data) ASSERT_EQ(x, 0.f);
}

TEST(PrescribedVelocity, RigidRotationIsExactOnFacesAndDivergenceFree) {
  const GridShape g = cube(20, 1.0, Vec3d(0.1, -0.2, 0.3));
  const Vec3d c(0.6, 0.3, 0.8), omega = Vec3d(0.3, -0.5, 0.8);
  Array3f u, v, w;
  fillRigidRotation(g, c, omega, u, v, w);
  const double L = g.dx * g.nx;
  const MacCheck m = checkMac(g, u, v, w, [&](const Vec3d& q) -> Vec3d {
    return rigidRotationVelocity(c, omega, g.origin + L * q) / L;
  });
  std::printf("[rotation] max face error %.3e, max |div| %.3e 1/s\n", m.maxError, m.maxDiv);
  EXPECT_LT(m.maxError, 1e-6);
  EXPECT_LT(m.maxDiv, 1e-5 * m.maxSpeed / g.dx);
  // Trilinear sampling of the MAC field between faces reproduces the linear field.
  const Vec3d p(0.47, 0.21, 0.66);
  EXPECT_LT((sampleMacVelocity(g, u, v, w, p) - rigidRotationVelocity(c, omega, p)).norm(), 1e-5);
}

}  // namespace
}  // namespace mb
