// The coupling pressure tool (engine/fluid/coupling.h): in still water under gravity the variable-density
// solve gives the hydrostatic pressure, and the force it puts on a body's surface is Archimedes' buoyancy,
// for a body fully under water and for one floating through the surface, against a wall, and for bodies
// lighter and heavier than the water.
#include "engine/fluid/coupling.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

namespace mb {
namespace {

constexpr std::uint8_t kF = std::uint8_t(CellKind::Fluid);
constexpr std::uint8_t kA = std::uint8_t(CellKind::Air);

struct Box {
  std::vector<Vec3f> v;
  std::vector<std::array<int, 3>> t;
};

Box boxSurface(const Vec3d& lo, const Vec3d& hi, int n) {
  // Each face split into n x n quads, outward counter-clockwise.
  Box b;
  auto face = [&](const Vec3d& o, const Vec3d& du, const Vec3d& dv) {
    const int base = int(b.v.size());
    for (int j = 0; j <= n; ++j)
      for (int i = 0; i <= n; ++i) b.v.push_back((o + du * (double(i) / n) + dv * (double(j) / n)).cast<float>());
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const int a = base + i + (n + 1) * j;
        b.t.push_back({a, a + 1, a + n + 2});
        b.t.push_back({a, a + n + 2, a + n + 1});
      }
  };
  const Vec3d d = hi - lo;
  face(lo, Vec3d(0, d.y(), 0), Vec3d(d.x(), 0, 0));                    // z-
  face(Vec3d(lo.x(), lo.y(), hi.z()), Vec3d(d.x(), 0, 0), Vec3d(0, d.y(), 0));  // z+
  face(lo, Vec3d(0, 0, d.z()), Vec3d(0, d.y(), 0));                    // x-
  face(Vec3d(hi.x(), lo.y(), lo.z()), Vec3d(0, d.y(), 0), Vec3d(0, 0, d.z()));  // x+
  face(lo, Vec3d(d.x(), 0, 0), Vec3d(0, 0, d.z()));                    // y-
  face(Vec3d(lo.x(), hi.y(), lo.z()), Vec3d(0, 0, d.z()), Vec3d(d.x(), 0, 0));  // y+
  return b;
}

// Water up to `level` in a 1 m box of n cells (walls, open top), at rest, one substep of gravity: the
// liquid's level set, kinds by it, u_old = g dt on every face, unit weights.
struct Tank {
  GridShape g;
  Array3u8 kind;
  Array3f phi, u, v, w;
  FaceWeights fw;
  DomainBoundary bc;
  static constexpr double dt = 0.01, rho = 1000, gy = -9.81;
  Tank(int n, double level) {
    g.nx = g.ny = g.nz = n;
    g.dx = 1.0 / n;
    kind.resize(n, n, n, kF);
    phi.resize(n, n, n);
    for (int k = 0; k < n; ++k)
      for (int j = 0; j < n; ++j)
        for (int i = 0; i < n; ++i) {
          const std::size_t idx = std::size_t(i) + std::size_t(n) * (j + std::size_t(n) * k);
          phi.data[idx] = float(g.cellCenter(i, j, k).y() - level);
          kind.data[idx] = phi.data[idx] < 0 ? kF : kA;
        }
    u.resize(n + 1, n, n);
    v.resize(n, n + 1, n, float(gy * dt));
    w.resize(n, n, n + 1);
    fw.x.resize(n + 1, n, n, 1.0f);
    fw.y.resize(n, n + 1, n, 1.0f);
    fw.z.resize(n, n, n + 1, 1.0f);
    bc.fill(BoundaryKind::Wall);
    bc[int(Side::YMax)] = BoundaryKind::Open;
  }
  CouplingSolveInput input() const {
    CouplingSolveInput in;
    in.grid = &g;
    in.kind = &kind;
    in.boundary = bc;
    in.weights = &fw;
    in.u = &u;
    in.v = &v;
    in.w = &w;
    in.liquidPhi = &phi;
    in.dt = dt;
    in.density = rho;
    return in;
  }
};

// The coupling solve to 1e-8 (checked converged).
MgpcgStats solveTight(const CouplingSolveInput& in, Array3f& p) {
  CouplingWorkspace ws;
  MgpcgOptions opt;
  opt.tolerance = 1e-8;
  opt.maxIterations = 200;
  const MgpcgStats st = solveCouplingPressure(in, opt, ws, p);
  EXPECT_TRUE(st.converged);
  return st;
}

// Water up to `level` in a 1 m box of n cells (walls, open top), a body [lo, hi] of density rhoBody at rest,
// one substep of gravity: the buoyancy on the body's surface.
double buoyancy(int n, double level, const Vec3d& lo, const Vec3d& hi, double rhoBody,
                double* exact = nullptr) {
  Tank t(n, level);
  const GridShape& g = t.g;
  const double rho = Tank::rho;
  // The body's cells are unknowns (Fluid) with phi 0; the faces touching them weigh rho / rhoBody.
  std::vector<std::uint8_t> body(g.cellCount(), 0);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const Vec3d c = g.cellCenter(i, j, k);
        const std::size_t idx = std::size_t(i) + std::size_t(n) * (j + std::size_t(n) * k);
        const bool in = (c.array() > lo.array()).all() && (c.array() < hi.array()).all();
        body[idx] = in;
        if (in) {
          t.phi.data[idx] = 0.0f;
          t.kind.data[idx] = kF;
        }
      }
  auto bodyAt = [&](int i, int j, int k) {
    return i >= 0 && j >= 0 && k >= 0 && i < n && j < n && k < n && body[std::size_t(i) + std::size_t(n) * (j + std::size_t(n) * k)];
  };
  const float wb = float(rho / rhoBody);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i <= n; ++i)
        if (bodyAt(i - 1, j, k) || bodyAt(i, j, k)) t.fw.x(i, j, k) = wb;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j <= n; ++j)
      for (int i = 0; i < n; ++i)
        if (bodyAt(i, j - 1, k) || bodyAt(i, j, k)) t.fw.y(i, j, k) = wb;
  for (int k = 0; k <= n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i)
        if (bodyAt(i, j, k - 1) || bodyAt(i, j, k)) t.fw.z(i, j, k) = wb;
  const CouplingSolveInput in = t.input();
  Array3f p;
  const MgpcgStats st = solveTight(in, p);
  PressureSampler sampler;
  sampler.build(in, p);
  const Box b = boxSurface(lo, hi, 16);
  std::vector<Vec3d> f;
  const Vec3d F = surfacePressureForces(sampler, b.v, b.t, f);
  const double sub = std::clamp(level - lo.y(), 0.0, hi.y() - lo.y());
  if (exact) *exact = rho * 9.81 * (hi.x() - lo.x()) * (hi.z() - lo.z()) * sub;
  EXPECT_NEAR(F.x(), 0.0, 1e-6 * std::abs(F.y()) + 1e-9);
  EXPECT_NEAR(F.z(), 0.0, 1e-6 * std::abs(F.y()) + 1e-9);
  return F.y();
}

TEST(CouplingPressure, SubmergedBodyFeelsArchimedes) {
  double exact;
  const double F = buoyancy(32, 0.8, Vec3d(0.3, 0.3, 0.3), Vec3d(0.6, 0.5, 0.6), 1000, &exact);
  std::printf("submerged box: buoyancy %.3f N vs %.3f (%+.3f%%)\n", F, exact, 100 * (F / exact - 1));
  EXPECT_NEAR(F / exact, 1.0, 1e-3);
}

TEST(CouplingPressure, FloatingBodyAtItsDraftFeelsNearlyItsWeight) {
  // A box of density 500 at its Archimedes draft, half under the surface: its weight. The solve treats
  // the body as a fluid of its density, which beside the water is not at rest (a light column spreads
  // on a heavy one), so the force differs from the weight by O(dx / the body's height): measured -4.9%
  // at 32 cells (5 cells tall), printed at 16, 32 and 64 cells.
  double err32 = 0;
  for (const int n : {16, 32, 64}) {
    double exact;
    const double F = buoyancy(n, 0.5, Vec3d(0.3, 0.42, 0.3), Vec3d(0.7, 0.58, 0.7), 500, &exact);
    std::printf("floating box at its draft, %d cells: buoyancy %.3f N vs its weight %.3f (%+.2f%%)\n", n, F, exact,
                100 * (F / exact - 1));
    if (n == 32) err32 = F / exact - 1;
  }
  EXPECT_LT(std::abs(err32), 0.06);
}

// The same tank, the body [lo, hi] of density rhoBody eliminated into the solve as a rigid body
// (addRigidCouplingBodies): the cells inside it are the liquid's or air's by the level set, u_old g dt
// everywhere and in the body (at rest, gravity alone predicted). Returns the solve's force on the body
// (its y component; x, z and the torque are checked to vanish) and the iterations.
double rigidBuoyancy(int n, double level, const Vec3d& lo, const Vec3d& hi, double rhoBody, int* iterations = nullptr,
                     double volume = 0.0) {
  Tank t(n, level);
  const GridShape& g = t.g;
  const double rho = Tank::rho, dt = Tank::dt, gy = Tank::gy;
  const Vec3d c = 0.5 * (lo + hi), h = 0.5 * (hi - lo);
  RigidCouplingBody body;
  body.centre = c;
  body.mass = rhoBody * 8 * h.prod();
  body.inertia = Eigen::Matrix3d::Zero();
  for (int a = 0; a < 3; ++a) body.inertia(a, a) = body.mass / 3 * (h.squaredNorm() - h[a] * h[a]);
  body.velocity = Vec3d(0, gy * dt, 0);
  body.lo = lo;
  body.hi = hi;
  body.distance = [c, h](const Vec3d& x) {
    const Vec3d q = (x - c).cwiseAbs() - h;
    return q.cwiseMax(0.0).norm() + std::min(q.maxCoeff(), 0.0);
  };
  body.volume = volume;
  body.area = 8 * (h.x() * h.y() + h.y() * h.z() + h.z() * h.x());
  std::vector<LowRankTerm> terms;
  addRigidCouplingBodies(g, t.bc, rho, {body}, t.kind, t.fw, t.u, t.v, t.w, terms);
  CouplingSolveInput in = t.input();
  in.rigid = &terms;
  Array3f p;
  const MgpcgStats st = solveTight(in, p);
  if (iterations) *iterations = st.iterations;
  const RigidWrench f = rigidCouplingWrench(g, terms[0], p);
  EXPECT_NEAR(f.force.x(), 0.0, 1e-6 * std::abs(f.force.y()) + 1e-9);
  EXPECT_NEAR(f.force.z(), 0.0, 1e-6 * std::abs(f.force.y()) + 1e-9);
  EXPECT_LT(f.torque.norm(), 1e-6 * std::abs(f.force.y()) + 1e-9);
  return f.force.y();
}

TEST(CouplingPressure, RigidBodyInTheSolveFloatsAtItsDraftAndConverges) {
  // The box of FloatingBodyAtItsDraftFeelsNearlyItsWeight, rigid in the solve: at its Archimedes draft the
  // force is its weight, to the fraction's accuracy at the box's edges, at every resolution, and the
  // solve's own body at rest stays at rest (U = U_old + dt F / m = 0).
  for (const int n : {16, 32, 64}) {
    int its = 0;
    const double weight = 500 * 9.81 * 0.4 * 0.16 * 0.4;
    const double F = rigidBuoyancy(n, 0.5, Vec3d(0.3, 0.42, 0.3), Vec3d(0.7, 0.58, 0.7), 500, &its);
    std::printf("rigid box at its draft, %d cells: force %.3f N vs its weight %.3f (%+.3f%%), %d iterations\n", n, F,
                weight, 100 * (F / weight - 1), its);
    // Measured +1.08% / +0.31% / +0.18% at 16 / 32 / 64 cells (the paper's solve: -4.76% / -4.87% / -11.63%).
    EXPECT_NEAR(F / weight, 1.0, n == 16 ? 0.02 : 0.005);
    EXPECT_LE(its, 20);
  }
}

TEST(CouplingPressure, RigidBodyInTheSolveSharesTheVolumeItIsGiven) {
  // Under water a rigid body's buoyancy is rho g times the volume its faces share with it: as the distance
  // has it (the box's edges and corners make that 0.5% more than the box at 32 cells), or the volume it is
  // given (the mass's), the distance moved along its normal to match it. The body's density is the water's
  // times that volume over the box's, so that it is neutral (a body that is not accelerates, and the
  // solve's force then carries its added mass too): at rest its force is its weight, rho g V.
  const Vec3d lo(0.3, 0.3, 0.3), hi(0.7, 0.46, 0.7);
  const double box = 0.4 * 0.16 * 0.4, g = 9.81;
  for (const double target : {0.0, box, 0.95 * box}) {
    const double volume = target > 0 ? target : box;
    const double F = rigidBuoyancy(32, 0.8, lo, hi, 1000 * volume / box, nullptr, target);
    const double expected = 1000 * g * volume;
    std::printf("submerged rigid box, volume %s: force %.3f N vs rho g V %.3f (%+.3f%%)\n",
                target == 0 ? "as the distance has it" : target == box ? "the box's" : "95% of the box's", F, expected,
                100 * (F / expected - 1));
    EXPECT_NEAR(F / expected, 1.0, target > 0 ? 0.002 : 0.01);
  }
}

}  // namespace
}  // namespace mb
