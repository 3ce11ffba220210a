// Checks of the removed (spray) particles (Losasso et al. 2006 section VI): a droplet thrown up over a
// pool flies ballistically (x0 + v0 t + g t^2 / 2 to float rounding) and rejoins the pool, every particle
// reincorporated; a dense ball of removed particles converts the cells its spheres reach into liquid
// (the union with the spheres) and gives the new liquid its velocity; no particle ends in a wall or an
// obstacle, contacts are inelastic with Coulomb friction; the transfer out of the particle level set
// keeps the negative particles with the grid velocity; everything bit-identical at 1 and 2 threads.
#include "engine/particles/removed_particles.h"

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <tuple>
#include <vector>

#include "engine/grid/interpolate.h"
#include "engine/levelset/shape.h"
#include "engine/mesh/material_grid.h"
#include "tests/support/grid_fill.h"

namespace mb {
namespace {

using test::fill;
using test::fillMac;

GridShape unitCube(int n) {
  GridShape g;
  g.nx = g.ny = g.nz = n;
  g.dx = 1.0 / n;
  return g;
}

/// Liquid volume of a level set: the smeared Heaviside of each cell (clamp(1/2 - phi/dx, 0, 1)) times dx^3.
double liquidVolume(const GridShape& g, const Array3f& phi) {
  double s = 0;
  for (float p : phi.data) s += std::clamp(0.5 - p / g.dx, 0.0, 1.0);
  return s * g.dx * g.dx * g.dx;
}

// A ball of droplets thrown up over a pool at y = 0.25. The droplets sit on the node columns (x, z at
// cell corners), 0.71 dx from every column of cell centres, so their spheres (r = 0.3 dx) reach no cell
// centre in flight: they fly until they fall back into the liquid, where phi < -r reincorporates them.
TEST(RemovedParticles, DropletThrownUpFallsBallisticallyAndRejoinsThePool) {
  const GridShape g = unitCube(32);
  Array3f phi;
  fill(g, phi, [](const Vec3d& p) { return p.y() - 0.25; });
  const Array3f phi0 = phi;
  const double volume0 = liquidVolume(g, phi);
  RemovedParticles rp;
  const Vec3d centre(0.5, 0.45, 0.5);
  const double R = 0.07;
  const Vec3f v0(0.f, 1.5f, 0.f);
  const float r = float(0.3 * g.dx);
  for (int k = 0; k <= g.nz; ++k)
    for (int i = 0; i <= g.nx; ++i)
      for (int j = 0; j < 2 * g.ny; ++j) {
        const Vec3d p(i * g.dx, (j + 0.25) * 0.5 * g.dx, k * g.dx);
        if ((p - centre).norm() < R) rp.push(p.cast<float>(), v0, r);
      }
  const std::size_t n = rp.size();
  ASSERT_GT(n, 50u);
  const RemovedParticles start = rp;
  const double yStart = double(std::max_element(start.position.begin(), start.position.end(),
                                                [](const Vec3f& a, const Vec3f& b) { return a.y() < b.y(); })->y());
  RemovedParticleOptions opt;
  ParticleLevelSetOptions plsOpt;
  plsOpt.minRadiusCells = 0.1;
  ParticleSet ps;
  RemovedWorkspace ws;
  const double dt = 1.0 / 240;
  const Vec3d gr = opt.gravity;
  double maxDev = 0, apex = 0;
  int steps = 0, firstContact = -1;
  std::size_t reincorporated = 0, converting = 0;
  for (; steps < 400 && rp.size() > 0; ++steps) {
    advanceRemovedParticles(g, opt, nullptr, dt, rp);
    if (firstContact < 0) {
      // Until the first particle is back in the pool every particle is still in the set, in order.
      const double t = (steps + 1) * dt;
      for (std::size_t p = 0; p < n; ++p) {
        const Vec3d x0 = start.position[p].cast<double>();
        const Vec3d exact = x0 + v0.cast<double>() * t + 0.5 * gr * t * t;
        maxDev = std::max(maxDev, (rp.position[p].cast<double>() - exact).norm());
        apex = std::max(apex, double(rp.position[p].y()));
      }
    }
    const ReincorporationStats st = reincorporateRemovedParticles(g, plsOpt, phi, rp, ps, ws);
    reincorporated += st.reincorporated;
    converting += st.converting;
    if (firstContact < 0 && (st.reincorporated || st.converting)) firstContact = steps;
  }
  std::printf("[droplet] %zu droplets, first back in the pool after %d steps (%.3f s), all back after %d; "
              "max deviation from x0 + v0 t + g t^2/2 before contact %.2e m (%.2e dx); top %.4f m "
              "(exact %.4f)\n",
              n, firstContact + 1, (firstContact + 1) * dt, steps, maxDev, maxDev / g.dx, apex,
              yStart + 1.5 * 1.5 / (2 * 9.81));
  ASSERT_GE(firstContact, 0);
  // Ballistic: the time to fall from y0 with v0 to y = 0.25 - r is sqrt-exact; the first contact must
  // come at the step the lowest droplet crosses phi = -r (within one step).
  const double yLow = centre.y() - R, drop = yLow - (0.25 - r);
  const double tHit = (1.5 + std::sqrt(1.5 * 1.5 + 2 * 9.81 * drop)) / 9.81;
  EXPECT_NEAR((firstContact + 1) * dt, tHit, 2 * dt);
  // Float rounding of ~100 steps of positions near 0.5 m: well below a thousandth of a cell.
  EXPECT_LT(maxDev, 1e-3 * g.dx);
  // The top of the flight, sampled once per step: within g dt^2 / 2 of y0 + v0^2 / (2 g).
  const double yTop = yStart + 1.5 * 1.5 / (2 * 9.81);
  EXPECT_NEAR(apex, yTop, 0.5 * 9.81 * dt * dt + 1e-5);
  // Rejoined: every droplet is a negative particle level set particle inside the pool again.
  EXPECT_EQ(rp.size(), 0u);
  EXPECT_EQ(reincorporated + converting, n);
  EXPECT_EQ(converting, 0u);
  ASSERT_EQ(ps.size(), n);
  for (std::size_t p = 0; p < n; ++p) {
    EXPECT_EQ(ps.sign[p], -1);
    EXPECT_EQ(ps.removed[p], 0);
    EXPECT_LT(sampleCells(g, phi, ps.position[p].cast<double>()), -ps.radius[p]);
  }
  // Liquid volume: droplets that fall back in make no new liquid and take none away.
  EXPECT_EQ(phi.data, phi0.data);
  EXPECT_EQ(liquidVolume(g, phi), volume0);
}

// A dense ball of removed particles (the melting solid's particles of the paper's Fig. 11, seeded at the
// particle level set's 64 per cell, r = r_max = dx/2) over the pool: the cells they fill become a liquid
// ball of about the ball's volume; the new liquid's faces take the droplets' velocity.
TEST(RemovedParticles, DenseBallConvertsCellsToLiquidWithItsMomentum) {
  const GridShape g = unitCube(32);
  Array3f phi;
  fill(g, phi, [](const Vec3d& p) { return p.y() - 0.25; });
  const double volume0 = liquidVolume(g, phi);
  Array3f u, v, w;
  fillMac(g, u, v, w, [](const Vec3d&) { return Vec3d(0, 0, 0); });
  RemovedParticles rp;
  const Vec3d centre(0.5, 0.6, 0.5);
  const double R = 5 * g.dx;
  const Vec3f vel(0.3f, -1.f, 0.2f);
  const float r = float(0.5 * g.dx);
  for (int k = 0; k < 4 * g.nz; ++k)
    for (int j = 0; j < 4 * g.ny; ++j)
      for (int i = 0; i < 4 * g.nx; ++i) {
        const Vec3d p = 0.25 * g.dx * Vec3d(i + 0.5, j + 0.5, k + 0.5);
        if ((p - centre).norm() < R) rp.push(p.cast<float>(), vel, r);
      }
  const std::size_t n = rp.size();
  ParticleLevelSetOptions plsOpt;
  ParticleSet ps;
  RemovedWorkspace ws;
  const ReincorporationStats st = reincorporateRemovedParticles(g, plsOpt, phi, rp, ps, ws);
  const double gained = liquidVolume(g, phi) - volume0;
  const double ball = 4.0 / 3 * std::numbers::pi * R * R * R;
  const double grown = 4.0 / 3 * std::numbers::pi * std::pow(R + r, 3);
  std::printf("[conversion] %zu particles: %zu converting, %zu reincorporated, %zu left; %zu cells converted; "
              "liquid gained %.3e m^3 (ball %.3e, ball grown by r %.3e)\n",
              n, st.converting, st.reincorporated, rp.size(), st.cellsConverted, gained, ball, grown);
  EXPECT_EQ(st.reincorporated + st.converting + rp.size(), n);
  EXPECT_EQ(ps.size(), st.reincorporated + st.converting);
  // At 64 per cell the ball's cells are full: nearly every particle converts.
  EXPECT_GT(st.converting, n / 2);
  // Liquid accounted in cells: the cells at least half full of particles, i.e. about the ball.
  const double cellsVolume = double(st.cellsConverted) * g.dx * g.dx * g.dx;
  EXPECT_NEAR(cellsVolume / ball, 1.0, 0.15);
  // The smeared Heaviside volume counts a full cell at phi = -dx/2 next to air as part-filled.
  EXPECT_GT(gained, 0.4 * ball);
  EXPECT_LT(gained, cellsVolume);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double d = (g.cellCenter(i, j, k) - centre).norm();
        if (d < R - g.dx) ASSERT_LT(phi(i, j, k), 0.f) << i << " " << j << " " << k;
        if (d > R + r + 1e-9 && g.cellCenter(i, j, k).y() > 0.25) ASSERT_GT(phi(i, j, k), 0.f);
      }
  // The particles that reached no centre are inside the new liquid now: the next call takes them in.
  const ReincorporationStats st2 = reincorporateRemovedParticles(g, plsOpt, phi, rp, ps, ws);
  std::printf("[conversion] second call: %zu reincorporated, %zu converting, %zu left\n", st2.reincorporated,
              st2.converting, rp.size());
  // Momentum: the faces of the new liquid ball (none borders the pool) take the common velocity; the
  // first call's cells are gone from the workspace after the second call, so redo the first.
  Array3f phi1;
  fill(g, phi1, [](const Vec3d& p) { return p.y() - 0.25; });
  RemovedParticles rp1;
  for (int k = 0; k < 4 * g.nz; ++k)
    for (int j = 0; j < 4 * g.ny; ++j)
      for (int i = 0; i < 4 * g.nx; ++i) {
        const Vec3d p = 0.25 * g.dx * Vec3d(i + 0.5, j + 0.5, k + 0.5);
        if ((p - centre).norm() < R) rp1.push(p.cast<float>(), vel, r);
      }
  ParticleSet ps1;
  reincorporateRemovedParticles(g, plsOpt, phi1, rp1, ps1, ws);
  const std::size_t faces = writeConvertedFaceVelocities(g, phi1, ws, u, v, w);
  std::size_t setU = 0, setV = 0, setW = 0;
  for (float x : u.data) {
    if (x == 0) continue;
    ++setU;
    ASSERT_NEAR(x, vel.x(), 1e-6);
  }
  for (float x : v.data) {
    if (x == 0) continue;
    ++setV;
    ASSERT_NEAR(x, vel.y(), 1e-6);
  }
  for (float x : w.data) {
    if (x == 0) continue;
    ++setW;
    ASSERT_NEAR(x, vel.z(), 1e-6);
  }
  std::printf("[conversion] %zu faces written (u %zu, v %zu, w %zu)\n", faces, setU, setV, setW);
  EXPECT_EQ(faces, setU + setV + setW);
  // Every face of every converted cell got a velocity (the ball does not touch the pool).
  for (std::uint32_t c : ws.convertedCells) {
    const int i = int(c % g.nx), j = int((c / g.nx) % g.ny), k = int(c / (std::size_t(g.nx) * g.ny));
    ASSERT_NEAR(u(i, j, k), vel.x(), 1e-6);
    ASSERT_NEAR(u(i + 1, j, k), vel.x(), 1e-6);
    ASSERT_NEAR(v(i, j, k), vel.y(), 1e-6);
    ASSERT_NEAR(v(i, j + 1, k), vel.y(), 1e-6);
    ASSERT_NEAR(w(i, j, k), vel.z(), 1e-6);
    ASSERT_NEAR(w(i, j, k + 1), vel.z(), 1e-6);
  }
}

// Sparse spray (8 particles per cell, an eighth of the density they are seeded at) carries an eighth of
// a cell of liquid per cell: it must not turn cells into liquid (that would make 8 times the liquid it
// carries); it stays in flight until it lands in the liquid or gathers.
TEST(RemovedParticles, SparseSprayMakesNoLiquid) {
  const GridShape g = unitCube(32);
  Array3f phi;
  fill(g, phi, [](const Vec3d& p) { return p.y() - 0.25; });
  const Array3f phi0 = phi;
  RemovedParticles rp;
  const Vec3d centre(0.5, 0.6, 0.5);
  for (int k = 0; k < 2 * g.nz; ++k)
    for (int j = 0; j < 2 * g.ny; ++j)
      for (int i = 0; i < 2 * g.nx; ++i) {
        const Vec3d p = 0.5 * g.dx * Vec3d(i + 0.5, j + 0.5, k + 0.5);
        if ((p - centre).norm() < 5 * g.dx) rp.push(p.cast<float>(), Vec3f(0, -1, 0), float(0.5 * g.dx));
      }
  const std::size_t n = rp.size();
  ParticleLevelSetOptions plsOpt;
  ParticleSet ps;
  RemovedWorkspace ws;
  const ReincorporationStats st = reincorporateRemovedParticles(g, plsOpt, phi, rp, ps, ws);
  EXPECT_EQ(st.converting, 0u);
  EXPECT_EQ(st.cellsConverted, 0u);
  EXPECT_EQ(rp.size(), n);
  EXPECT_EQ(phi.data, phi0.data);
}

// A droplet rejoins the liquid once its sphere is inside it (phi < -r): one 1.4 r below the surface does,
// one 0.6 r above it stays spray (PhysBAM would take that one too: see reincorporateRemovedParticles).
TEST(RemovedParticles, ADropletInsideTheLiquidRejoinsItAndOneAboveStaysSpray) {
  const GridShape g = unitCube(16);
  Array3f phi;
  fill(g, phi, [](const Vec3d& p) { return p.y() - 0.25; });
  const float r = float(0.3 * g.dx);
  RemovedParticles rp;
  rp.push(Vec3f(0.5f, float(0.25 - 1.4 * r), 0.5f), Vec3f::Zero(), r);
  rp.push(Vec3f(0.3f, float(0.25 + 0.6 * r), 0.3f), Vec3f::Zero(), r);
  ParticleLevelSetOptions plsOpt;
  ParticleSet ps;
  RemovedWorkspace ws;
  const ReincorporationStats st = reincorporateRemovedParticles(g, plsOpt, phi, rp, ps, ws);
  EXPECT_EQ(st.reincorporated, 1u);
  ASSERT_EQ(ps.size(), 1u);
  EXPECT_FLOAT_EQ(ps.position[0].y(), float(0.25 - 1.4 * r));
  ASSERT_EQ(rp.size(), 1u);
  EXPECT_FLOAT_EQ(rp.position[0].y(), float(0.25 + 0.6 * r));
}

// The conversion rule's edge: a cell holding exactly half of particles_per_cell droplets would take phi =
// (1/2 - 1/2) dx = 0, which the projection counts as air, while its droplets had left the spray: their
// volume vanished from both. Exactly half stays spray (its volume counted as spray); one more converts,
// and the cell is liquid (phi < 0).
TEST(RemovedParticles, HalfACellOfDropletsStaysSprayAndOneMoreConvertsToLiquid) {
  const GridShape g = unitCube(16);
  ParticleLevelSetOptions plsOpt;  // 64 per cell, conversion above one half
  for (const int count : {32, 33}) {
    Array3f phi;
    fill(g, phi, [](const Vec3d& p) { return p.y() - 0.25; });
    RemovedParticles rp;
    // In cell (8, 12, 8), well above the pool, on a 4x4x4 sub-lattice (radius 0.1 dx: none reaches a
    // neighbouring cell centre).
    for (int q = 0; q < count; ++q) {
      const Vec3d p = g.dx * (Vec3d(8, 12, 8) + (Vec3d(q % 4, (q / 4) % 4, q / 16) + Vec3d(0.5, 0.5, 0.5)) / 4);
      rp.push(p.cast<float>(), Vec3f::Zero(), float(0.1 * g.dx));
    }
    ParticleSet ps;
    RemovedWorkspace ws;
    const ReincorporationStats st = reincorporateRemovedParticles(g, plsOpt, phi, rp, ps, ws);
    const float cellPhi = phi(8, 12, 8);
    std::printf("[conversion] %d droplets in a cell: %zu converted, cell phi %.3f dx\n", count, st.converting,
                cellPhi / g.dx);
    if (count == 32) {
      EXPECT_EQ(st.converting, 0u);
      EXPECT_EQ(rp.size(), 32u);
      EXPECT_GT(cellPhi, 0.f);
    } else {
      EXPECT_EQ(st.converting, 33u);
      EXPECT_EQ(st.cellsConverted, 1u);
      EXPECT_LT(cellPhi, 0.f);
      EXPECT_NEAR(cellPhi / g.dx, 0.5 - 33.0 / 64, 1e-6);
    }
  }
}

// Air markers in a cell that droplets turn into liquid leave with the conversion (a melting solid's
// interior is air to the level set and reseeding fills it with positive particles before its melt
// arrives; left there, they would carve the new liquid out again at the next correction). Markers in
// cells that stay air keep their place.
TEST(RemovedParticles, CellsTheDropletsMakeLiquidLoseTheirAirMarkers) {
  const GridShape g = unitCube(16);
  Array3f phi;
  fill(g, phi, [](const Vec3d& p) { return p.y() - 0.25; });
  ParticleLevelSetOptions plsOpt;
  RemovedParticles rp;
  for (int q = 0; q < 40; ++q) {  // 40 of 64: cell (8, 12, 8) converts
    const Vec3d p = g.dx * (Vec3d(8, 12, 8) + (Vec3d(q % 4, (q / 4) % 4, q / 16) + Vec3d(0.5, 0.5, 0.5)) / 4);
    rp.push(p.cast<float>(), Vec3f::Zero(), float(0.1 * g.dx));
  }
  ParticleSet ps;
  auto addAir = [&](const Vec3d& p) {
    const std::size_t q = ps.size();
    ps.resize(q + 1);
    ps.position[q].x() = float(p.x()); ps.position[q].y() = float(p.y()); ps.position[q].z() = float(p.z());
    ps.radius[q] = float(0.3 * g.dx);
    ps.sign[q] = 1;
    ps.removed[q] = 0;
  };
  addAir(g.dx * Vec3d(8.3, 12.7, 8.6));  // in the converting cell
  addAir(g.dx * Vec3d(9.3, 12.7, 8.6));  // in its neighbour, which stays air
  RemovedWorkspace ws;
  const ReincorporationStats st = reincorporateRemovedParticles(g, plsOpt, phi, rp, ps, ws);
  ASSERT_EQ(st.cellsConverted, 1u);
  ASSERT_EQ(ps.size(), 42u);
  EXPECT_EQ(ps.removed[0], 1) << "the marker in the new liquid";
  EXPECT_EQ(ps.removed[1], 0) << "the marker next to it";
  for (std::size_t q = 2; q < ps.size(); ++q) EXPECT_EQ(ps.sign[q], -1);
}

// A single cell converted next to the pool keeps the pool's face velocity on the shared face.
TEST(RemovedParticles, ConvertedCellKeepsThePoolsVelocityOnTheSharedFace) {
  const GridShape g = unitCube(16);
  Array3f phi, u, v, w;
  // Pool: cells j < 4 (surface at y = 4 dx).
  fill(g, phi, [&](const Vec3d& p) { return p.y() - 4 * g.dx; });
  fillMac(g, u, v, w, [](const Vec3d&) { return Vec3d(0.5, 0.25, -0.5); });
  RemovedParticles rp;
  // A cell's worth of spray (64 particles, the seeding density) filling cell (7, 4, 7), just above the
  // pool, moving down.
  const Vec3d corner = g.cellCenter(7, 4, 7) - Vec3d::Constant(0.5 * g.dx);
  for (int c = 0; c < 64; ++c)
    rp.push((corner + 0.25 * g.dx * Vec3d(c % 4 + 0.5, (c / 4) % 4 + 0.5, c / 16 + 0.5)).cast<float>(),
            Vec3f(1, -2, 3), float(0.4 * g.dx));
  ParticleLevelSetOptions plsOpt;
  ParticleSet ps;
  RemovedWorkspace ws;
  const ReincorporationStats st = reincorporateRemovedParticles(g, plsOpt, phi, rp, ps, ws);
  EXPECT_EQ(st.converting, 64u);
  EXPECT_EQ(st.cellsConverted, 1u);
  EXPECT_NEAR(phi(7, 4, 7), -0.5 * g.dx, 1e-6);  // a full cell
  const std::size_t faces = writeConvertedFaceVelocities(g, phi, ws, u, v, w);
  EXPECT_EQ(faces, 5u);
  EXPECT_EQ(v(7, 4, 7), 0.25f);  // the face shared with the pool keeps the liquid's velocity
  EXPECT_NEAR(v(7, 5, 7), -2.f, 1e-5);  // an average of 64 weighted terms
  EXPECT_NEAR(u(7, 4, 7), 1.f, 1e-5);
  EXPECT_NEAR(u(8, 4, 7), 1.f, 1e-5);
  EXPECT_NEAR(w(7, 4, 7), 3.f, 1e-5);
  EXPECT_NEAR(w(7, 4, 8), 3.f, 1e-5);
  EXPECT_EQ(u(6, 4, 7), 0.5f);  // untouched elsewhere
  // The next call forgets these cells: nothing is written twice.
  reincorporateRemovedParticles(g, plsOpt, phi, rp, ps, ws);
  EXPECT_EQ(writeConvertedFaceVelocities(g, phi, ws, u, v, w), 0u);
}

// Walls and an obstacle: droplets sprayed in every direction in a closed box holding a solid ball never
// end a step with the centre inside the ball or the sphere through a wall.
TEST(RemovedParticles, NoParticleEndsInsideAWallOrAnObstacle) {
  GridShape g = unitCube(24);
  g.origin = Vec3d(-0.3, 0.1, 0.2);
  const Vec3d c = g.origin + Vec3d(0.5, 0.35, 0.5);
  const double Rs = 0.2;
  Array3f solid;
  fill(g, solid, [&](const Vec3d& p) { return (p - c).norm() - Rs; });
  RemovedParticles rp;
  for (std::uint32_t s = 0; s < 3000; ++s) {
    auto rnd = [&](std::uint32_t k) { return particleRandom(7, 0, s, 0, k); };
    Vec3d p = g.origin + Vec3d(rnd(0), rnd(1), rnd(2));
    if ((p - c).norm() < Rs + 0.05) p = c + (p - c).normalized() * (Rs + 0.05);
    const Vec3d vel = 4.0 * Vec3d(rnd(3) - 0.5, rnd(4) - 0.5, rnd(5) - 0.5);
    rp.push(p.cast<float>(), vel.cast<float>(), float((0.1 + 0.4 * rnd(6)) * g.dx));
  }
  RemovedParticleOptions opt;
  const double dt = 1.0 / 200;
  // Mechanical energy per unit mass, 1/2 |v|^2 - g . x (kinetic energy alone grows in free fall): free
  // flight keeps it (exactly, up to float rounding), inelastic contacts and friction only take it away.
  // The one gain allowed is the contact's projection, which lifts a particle that sank into a surface
  // during the step back onto it (plus a hundredth of a cell off a solid): g (|v_n| dt + 0.01 dx) at
  // most, less than the 1/2 v_n^2 the same contact removes except at the slowest impacts.
  auto energy = [&](std::size_t p) {
    const Vec3d x = rp.position[p].cast<double>(), v = rp.velocity[p].cast<double>();
    return 0.5 * v.squaredNorm() - opt.gravity.dot(x);
  };
  auto kinetic = [&] {
    double k = 0;
    for (std::size_t p = 0; p < rp.size(); ++p) k += 0.5 * rp.velocity[p].cast<double>().squaredNorm();
    return k;
  };
  const double kinetic0 = kinetic();
  std::vector<double> e(rp.size());
  for (std::size_t p = 0; p < rp.size(); ++p) e[p] = energy(p);
  double total0 = 0;
  for (double x : e) total0 += x;
  double worstGain = 0, worstTotalGain = -1e9, totalPrev = total0;
  const int steps = 400;
  std::vector<double> kineticAt;
  double minSolid = 1e9, minExact = 1e9, minWall = 1e9;
  for (int step = 0; step < steps; ++step) {
    ASSERT_EQ(advanceRemovedParticles(g, opt, &solid, dt, rp), 0u);
    double total = 0;
    for (std::size_t p = 0; p < rp.size(); ++p) {
      const Vec3d x = rp.position[p].cast<double>();
      const double s = sampleCells(g, solid, x);
      ASSERT_GE(s, 0.0) << "particle " << p << " step " << step;
      minSolid = std::min(minSolid, s);
      minExact = std::min(minExact, (x - c).norm() - Rs);
      for (int a = 0; a < 3; ++a) {
        const double lo = x[a] - g.origin[a] - rp.radius[p], hi = g.origin[a] + g.dx * 24 - x[a] - rp.radius[p];
        minWall = std::min({minWall, lo, hi});
      }
      const double ep = energy(p);
      worstGain = std::max(worstGain, ep - e[p]);
      e[p] = ep;
      total += ep;
    }
    worstTotalGain = std::max(worstTotalGain, total - totalPrev);
    totalPrev = total;
    if ((step + 1) % 100 == 0) kineticAt.push_back(kinetic());
  }
  std::printf("[collision] after %d steps: min solid phi %.2e dx (exact distance %.3f dx), min wall gap %.2e dx\n",
              steps, minSolid / g.dx, minExact / g.dx, minWall / g.dx);
  EXPECT_GE(minWall, -1e-6);  // float rounding of origin + r
  // The trilinear solid distance is within a fraction of a cell of the exact one.
  EXPECT_GT(minExact, -0.1 * g.dx);
  // Energy: no particle gains more than the projection's lift in a step, and the spray's total never grows.
  // |v_n| <= 5.6 m/s: launched at up to 2 sqrt(3) m/s, falling at most 1 m.
  const double lift = 9.81 * (5.6 * dt + 0.011 * g.dx);
  std::size_t moving = 0;
  double maxSpeed = 0;
  for (std::size_t p = 0; p < rp.size(); ++p) {
    const double sp = rp.velocity[p].cast<double>().norm();
    maxSpeed = std::max(maxSpeed, sp);
    moving += sp > 0;
  }
  std::printf("[collision] energy per unit mass: worst gain of a particle in a step %.2e J/kg (bound %.2e), worst "
              "step change of the total %+.3e of %.3e J/kg; kinetic energy %.3e at the start, then every 0.5 s:",
              worstGain, lift, worstTotalGain, total0, kinetic0);
  for (double k : kineticAt) std::printf(" %.3e", k);
  std::printf("; after 2 s %zu of %zu particles still move, max speed %.2e m/s\n", moving, rp.size(), maxSpeed);
  EXPECT_LT(worstGain, lift);
  EXPECT_LE(worstTotalGain, 0.0);
  // Everything comes to rest on the floor or the ball (inelastic contacts, friction): measured after 2 s,
  // 5 of 3000 particles still move and 4e-5 of the kinetic energy is left. Those few crept off the ball:
  // the contact's projection lifts a resting particle along the (trilinear) normal each step, which on a
  // slope moves it downhill by 1/2 g dt^2 sin(theta) even where friction holds its velocity at zero.
  EXPECT_LT(kineticAt.back(), 1e-4 * kinetic0);
  EXPECT_LT(moving, rp.size() / 200);
}

// Coulomb friction on the floor: the normal velocity (g dt per step) is removed, the sliding speed
// drops by mu g per second until it stops; the wall keeps the sphere in the box.
TEST(RemovedParticles, SlidingOnTheFloorDeceleratesAtMuG) {
  const GridShape g = unitCube(16);
  RemovedParticles rp;
  const float r = float(0.25 * g.dx);
  rp.push(Vec3f(0.2f, r, 0.5f), Vec3f(1.f, 0.f, 0.f), r);
  RemovedParticleOptions opt;
  opt.friction = 0.5;
  const double dt = 1e-3;
  double x = 0.2, vx = 1;
  for (int s = 0; s < 100; ++s) {
    advanceRemovedParticles(g, opt, nullptr, dt, rp);
    x += vx * dt;
    vx -= 0.5 * 9.81 * dt;
  }
  std::printf("[friction] after 0.1 s: vx %.5f (mu g law %.5f), y - r %.2e\n", rp.velocity[0].x(), vx, rp.position[0].y() - r);
  EXPECT_NEAR(rp.velocity[0].x(), vx, 1e-4);
  EXPECT_NEAR(rp.position[0].x(), x, 1e-4);
  EXPECT_EQ(rp.velocity[0].y(), 0.f);
  EXPECT_FLOAT_EQ(rp.position[0].y(), r);
  // Into a side wall at an angle: the normal part is gone, and friction takes mu |v_n| of the tangential.
  RemovedParticles hit;
  hit.push(Vec3f(1.f - r, 0.5f, 0.5f), Vec3f(2.f, 0.f, 1.f), r);
  opt.gravity = Vec3d::Zero();
  advanceRemovedParticles(g, opt, nullptr, dt, hit);
  EXPECT_EQ(hit.velocity[0].x(), 0.f);
  EXPECT_NEAR(hit.velocity[0].z(), 1.f - 0.5f * 2.f, 1e-6);
  EXPECT_FLOAT_EQ(hit.position[0].x(), 1.f - r);
  // Through an open side the particle leaves the domain.
  opt.boundary[int(Side::XMax)] = BoundaryKind::Open;
  RemovedParticles out;
  out.push(Vec3f(1.f - 0.001f, 0.5f, 0.5f), Vec3f(2.f, 0.f, 0.f), r);
  EXPECT_EQ(advanceRemovedParticles(g, opt, nullptr, 0.01, out), 1u);
  EXPECT_EQ(out.size(), 0u);
}

// Transfer out of the particle level set: removed negatives keep position and radius and take the
// MAC velocity there; removed positives are dropped; the rest keep their order.
TEST(RemovedParticles, TransferTakesNegativesWithTheGridVelocity) {
  const GridShape g = unitCube(20);
  Array3f u, v, w;
  const Vec3d c(0.5, 0.5, 0.5), omega(0.2, -0.4, 1.0);
  fillMac(g, u, v, w, [&](const Vec3d& p) { return omega.cross(p - c); });
  ParticleSet ps;
  ps.resize(200);
  for (std::size_t p = 0; p < 200; ++p) {
    ps.position[p].x() = float(particleRandom(3, 0, p, 0, 0));
    ps.position[p].y() = float(particleRandom(3, 0, p, 0, 1));
    ps.position[p].z() = float(particleRandom(3, 0, p, 0, 2));
    ps.radius[p] = float(0.1 * g.dx + 0.001 * p);
    ps.sign[p] = p % 2 ? 1 : -1;
    ps.removed[p] = p % 3 == 0;
  }
  const ParticleSet before = ps;
  RemovedParticles rp;
  rp.push(Vec3f(0.1f, 0.1f, 0.1f), Vec3f::Zero(), 0.01f);  // already there: stays first
  const RemovedTransferStats st = transferRemovedParticles(g, u, v, w, ps, rp);
  std::size_t neg = 0, pos = 0;
  for (std::size_t p = 0; p < 200; ++p) {
    if (p % 3) continue;
    (p % 2 ? pos : neg)++;
  }
  EXPECT_EQ(st.moved, neg);
  EXPECT_EQ(st.dropped, pos);
  ASSERT_EQ(rp.size(), 1 + neg);
  ASSERT_EQ(ps.size(), 200 - neg - pos);
  std::size_t q = 1, kept = 0;
  for (std::size_t p = 0; p < 200; ++p) {
    if (p % 3 == 0) {
      if (p % 2) continue;
      EXPECT_EQ(rp.position[q].x(), before.position[p].x());
      EXPECT_EQ(rp.radius[q], before.radius[p]);
      const Vec3d exact = omega.cross(before.position[p].cast<double>() - c);
      // Linear field: trilinear sampling is exact inside the faces' box; near the walls the clamped
      // sample is off by at most half a cell of the gradient (|omega| dx / 2).
      EXPECT_LT((rp.velocity[q].cast<double>() - exact).norm(), 0.5 * omega.norm() * g.dx + 1e-5);
      ++q;
    } else {
      EXPECT_EQ(ps.position[kept].x(), before.position[p].x());
      EXPECT_EQ(ps.sign[kept], before.sign[p]);
      EXPECT_EQ(ps.removed[kept], 0);
      ++kept;
    }
  }
}

TEST(RemovedParticles, BitIdenticalAtOneAndTwoThreads) {
  GridShape g = unitCube(24);
  Array3f phi, solid;
  fill(g, phi, [](const Vec3d& p) { return p.y() - 0.3; });
  fill(g, solid, [](const Vec3d& p) { return (p - Vec3d(0.3, 0.3, 0.6)).norm() - 0.15; });
  auto run = [&](int threads) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
    RemovedParticles rp;
    for (std::uint32_t s = 0; s < 20000; ++s) {
      auto rnd = [&](std::uint32_t k) { return particleRandom(11, 0, s, 0, k); };
      Vec3d p(rnd(0), 0.45 + 0.5 * rnd(1), rnd(2));
      rp.push(p.cast<float>(), Vec3f(float(rnd(3) - 0.5), float(2 * rnd(4)), float(rnd(5) - 0.5)),
              float((0.1 + 0.4 * rnd(6)) * g.dx));
    }
    Array3f ph = phi;
    ParticleSet ps;
    RemovedWorkspace ws;
    ParticleLevelSetOptions o;
    RemovedParticleOptions opt;
    for (int s = 0; s < 60; ++s) {
      advanceRemovedParticles(g, opt, &solid, 1.0 / 120, rp);
      reincorporateRemovedParticles(g, o, ph, rp, ps, ws);
    }
    return std::tuple{rp, ps, ph};
  };
  const auto [ra, pa, fa] = run(1);
  const auto [rb, pb, fb] = run(2);
  std::printf("[determinism] %zu still flying, %zu reincorporated\n", ra.size(), pa.size());
  EXPECT_GT(pa.size(), 0u);
  EXPECT_EQ(ra.position, rb.position);
  EXPECT_EQ(ra.velocity, rb.velocity);
  EXPECT_EQ(pa.position, pb.position);
  EXPECT_EQ(fa.data, fb.data);
}

// The contact tests' solid: a 0.2 m block centred at (0.5, 0.3, 0.5), its lattice and material level set.
struct ContactBlock {
  ShapeDef box;
  BccLattice lat;
  MaterialGrid phi;
  ContactBlock() {
    box.kind = ShapeKind::Box;
    box.center = Vec3d(0.5, 0.3, 0.5);
    box.halfExtents = Vec3d(0.1, 0.1, 0.1);
    lat = bccLatticeAround(box.center - box.halfExtents, box.center + box.halfExtents, 0.04, 2);
    buildMaterialGrid(lat.cells * lat.unitsPerCell() + Vec3i::Ones(), lat.unit(), float(lat.h0 + 4 * lat.unit()),
                      [&](const Vec3i& l) { return signedDistance(box, lat.position(l)); }, phi);
  }
};

// Spray meets a solid given by its material level set: dropped onto a block it comes to rest on the top
// face; inside a moving rigid block (turned 90 degrees about z) it is put on the surface nearest to it
// and leaves with the block's normal velocity, keeping its own tangential velocity.
TEST(RemovedParticles, SprayLandsOnASolidAndMovesWithIt) {
  const ContactBlock block;
  const ShapeDef& box = block.box;
  const BccLattice& lat = block.lat;
  const MaterialGrid& phi = block.phi;
  const GridShape g = unitCube(32);
  RemovedParticleOptions opt;
  RemovedParticles rp;
  rp.push(Vec3f(0.52f, 0.6f, 0.47f), Vec3f::Zero(), float(0.2 * g.dx));
  const double dt = 1.0 / 240;
  for (int step = 0; step < 240; ++step) {
    advanceRemovedParticles(g, opt, nullptr, dt, rp);
    collideRemovedParticlesWithSolid(phi, lat, SolidPlacement{}, opt.friction, rp);
  }
  ASSERT_EQ(rp.size(), 1u);
  std::printf("[solid contact] droplet at rest at y = %.5f (top face 0.4), speed %.2e m/s\n", rp.position[0].y(),
              rp.velocity[0].norm());
  // One step of gravity lands it a little inside before the contact puts it back on the face.
  EXPECT_NEAR(rp.position[0].y(), 0.4, 1e-3);
  EXPECT_NEAR(rp.position[0].x(), 0.52f, 1e-6);
  EXPECT_LT(rp.velocity[0].norm(), 9.81 * dt + 1e-6);
  // A rigid placement: the block's material centre c sits at x, turned 90 degrees about z, moving at v.
  SolidPlacement pl;
  pl.c = box.center;
  pl.x = Vec3d(0.3, 0.6, 0.5);
  pl.q = Eigen::Quaterniond(Eigen::AngleAxisd(0.5 * 3.14159265358979, Vec3d::UnitZ()));
  pl.v = Vec3d(0, 2, 0);
  RemovedParticles in;
  // 0.02 m below the block's top face in the world (its material +x face after the turn).
  in.push(Vec3f(0.3f, 0.68f, 0.5f), Vec3f(0.5f, -1.0f, 0.25f), float(0.2 * g.dx));
  EXPECT_EQ(collideRemovedParticlesWithSolid(phi, lat, pl, 0.0, in), 1u);
  EXPECT_NEAR(in.position[0].y(), 0.7, 2e-3);
  EXPECT_NEAR(in.velocity[0].y(), 2.0, 1e-5);   // the block's normal velocity
  EXPECT_NEAR(in.velocity[0].x(), 0.5, 1e-5);   // tangential kept (no friction)
  EXPECT_NEAR(in.velocity[0].z(), 0.25, 1e-5);
}

// The same contact with a deformable solid, mapped through its mesh: a block squashed to 0.8 of its height
// catches a droplet on its world top face; inside a sheared block moving sideways a droplet is put on the
// image of the nearest material surface point, with the solid's velocity along the sheared face's world
// normal (the material normal through F^-T) and its own tangential velocity.
TEST(RemovedParticles, SprayLandsOnADeformedSolidAndMovesWithIt) {
  const ContactBlock block;
  const ShapeDef& box = block.box;
  const BccLattice& lat = block.lat;
  const MaterialGrid& phi = block.phi;
  const TetMesh mesh = buildTetMesh(lat, [&](const Vec3d& p) { return signedDistance(box, p); });
  // Nodes at x0 + A (X - c), moving at V.
  auto place = [&](const Eigen::Matrix3d& A, const Vec3d& x0, const Vec3d& V, std::vector<double>& x, std::vector<double>& v) {
    x.clear();
    v.clear();
    for (const Vec3f& X : mesh.nodeMaterial) {
      const Vec3d p = x0 + A * (X.cast<double>() - box.center);
      x.insert(x.end(), {p.x(), p.y(), p.z()});
      v.insert(v.end(), {V.x(), V.y(), V.z()});
    }
  };
  const GridShape g = unitCube(32);
  RemovedParticleOptions opt;
  DeformedContactWorkspace ws;
  std::vector<double> x, v;
  Eigen::Matrix3d squash = Eigen::Matrix3d::Identity();
  squash(1, 1) = 0.8;
  place(squash, Vec3d(0.5, 0.3, 0.5), Vec3d::Zero(), x, v);
  RemovedParticles rp;
  rp.push(Vec3f(0.52f, 0.6f, 0.47f), Vec3f::Zero(), float(0.2 * g.dx));
  const double dt = 1.0 / 240;
  for (int step = 0; step < 240; ++step) {
    advanceRemovedParticles(g, opt, nullptr, dt, rp);
    collideRemovedParticlesWithDeformedSolid(g, phi, lat, mesh, x, v, opt.friction, rp, ws);
  }
  ASSERT_EQ(rp.size(), 1u);
  std::printf("[deformed contact] droplet at rest at y = %.5f (squashed top face 0.38), speed %.2e m/s\n", rp.position[0].y(),
              rp.velocity[0].norm());
  EXPECT_NEAR(rp.position[0].y(), 0.38, 1e-3);
  EXPECT_NEAR(rp.position[0].x(), 0.52f, 1e-5);
  EXPECT_LT(rp.velocity[0].norm(), 9.81 * dt + 1e-6);
  // Sheared (x += 0.5 (y - c_y)) and moving along +x: the material +x face is the world plane
  // x - 0.5 (y - 0.3) = 0.4 + 0.1, of normal (1, -0.5, 0) / |.|.
  Eigen::Matrix3d shear = Eigen::Matrix3d::Identity();
  shear(0, 1) = 0.5;
  const Vec3d V(0.3, 0.0, 0.0);
  place(shear, Vec3d(0.4, 0.3, 0.5), V, x, v);
  RemovedParticles in;
  in.push(Vec3f(0.49f, 0.32f, 0.5f), Vec3f(0.0f, 0.0f, 0.25f), float(0.2 * g.dx));  // material (0.58, 0.32, 0.5)
  EXPECT_EQ(collideRemovedParticlesWithDeformedSolid(g, phi, lat, mesh, x, v, 0.0, in, ws), 1u);
  const Vec3d nw = Vec3d(1, -0.5, 0).normalized();
  const Vec3d xs = in.position[0].cast<double>(), vs(in.velocity[0].cast<double>());
  EXPECT_NEAR(xs.x(), 0.4 + 0.1 + 0.5 * 0.02, 2e-3);  // the image of material (0.6, 0.32, 0.5)
  EXPECT_NEAR(xs.y(), 0.32, 2e-3);
  EXPECT_NEAR(vs.dot(nw), V.dot(nw), 1e-5);       // the solid's normal velocity
  EXPECT_NEAR(vs.z(), 0.25, 1e-5);                // tangential kept (no friction)
  const Vec3d t = (Vec3d(0, 0, 0.25) - V) - (Vec3d(0, 0, 0.25) - V).dot(nw) * nw;
  EXPECT_NEAR((vs - V - t).norm(), 0.0, 1e-5);
}

}  // namespace
}  // namespace mb
