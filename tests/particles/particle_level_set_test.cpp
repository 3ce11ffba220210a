// Checks of the particle level set (Enright, Fedkiw, Ferziger, Mitchell 2002): seeding fills each band
// cell with the right count, each particle on its own side inside the band; Zalesak's slotted disk keeps
// more of its area with particles than the plain WENO5 level set and loses under 0.3%; error correction
// repairs a level set pulled off the particles; the batched advection equals the plain RK3 bit for bit;
// every tool is bit-identical at 1 and 2 threads.
#include "tests/support/grid_fill.h"
#include "engine/particles/particle_level_set.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>

#include "engine/grid/interpolate.h"
#include "engine/levelset/evolve.h"
#include "engine/levelset/geometry.h"
#include "engine/levelset/reinit.h"
#include "engine/levelset/shape.h"

namespace mb {
namespace {

using test::fill;
using test::fillMac;

// phi at a particle as the particle level set reads it: continued linearly between the outermost cell
// centres and the walls (sampleCentresContinued).
float phiAt(const GridShape& g, const Array3f& phi, const ParticleSet& ps, std::size_t p) {
  const Vec3d X = toIndexSpace(g, ps.position[p].cast<double>());
  return sampleCentresContinued(phi, float(X.x()), float(X.y()), float(X.z()));
}

// ---------------------------------------------------------------------------------------------------------
// Seeding.

TEST(ParticleSeeding, RightCountPerBandCellAndEveryParticleOnItsSide) {
  GridShape g;
  g.nx = 20; g.ny = 18; g.nz = 16; g.dx = 0.05;
  g.origin = Vec3d(0.3, -0.2, 0.1);
  const Vec3d c = g.origin + Vec3d(0.51, 0.46, 0.4);
  Array3f phi;
  fill(g, phi, [&](const Vec3d& p) { return (p - c).norm() - 0.25; });
  ParticleLevelSetOptions opt;
  opt.particlesPerCell = 16;
  ParticleWorkspace ws;
  std::size_t bandCells = 0;
  for (float p : phi.data) bandCells += std::abs(p) < 3 * g.dx;

  // Without attraction every particle stays in the cell that drew it: exactly N in each band cell.
  {
    ParticleLevelSetOptions o0 = opt;
    o0.attractionIterations = 0;
    ParticleSet ps;
    const std::size_t n = seedParticles(g, phi, o0, ps, ws);
    ASSERT_EQ(n, bandCells * o0.particlesPerCell);
    Array3<int> count;
    count.resize(g.nx, g.ny, g.nz, 0);
    for (std::size_t p = 0; p < n; ++p) {
      const Vec3d X = toIndexSpace(g, ps.position[p].cast<double>());
      ++count(int(std::floor(X.x())), int(std::floor(X.y())), int(std::floor(X.z())));
      const float d = ps.sign[p] * phiAt(g, phi, ps, p);
      ASSERT_GE(d, 0.f);
      ASSERT_GE(ps.radius[p], float(0.1 * g.dx) * (1 - 1e-6f));
      ASSERT_LE(ps.radius[p], float(0.5 * g.dx) * (1 + 1e-6f));
    }
    for (std::size_t cidx = 0; cidx < phi.size(); ++cidx)
      ASSERT_EQ(count.data[cidx], std::abs(phi.data[cidx]) < 3 * g.dx ? o0.particlesPerCell : 0);
  }

  // With attraction: the same count; every particle on its own side and (nearly all) at s phi in
  // [r_min, b_max]; the share of positive particles is the outer shell's share of the band's volume
  // (the goal levels are uniform in distance, and |grad phi| = 1).
  ParticleSet ps;
  const std::size_t n = seedParticles(g, phi, opt, ps, ws);
  ASSERT_EQ(n, bandCells * opt.particlesPerCell);
  std::size_t inBand = 0, positive = 0;
  for (std::size_t p = 0; p < n; ++p) {
    const float d = ps.sign[p] * phiAt(g, phi, ps, p);
    ASSERT_GE(d, 0.f) << "particle " << p;
    inBand += d >= float(0.1 * g.dx) * (1 - 1e-5f) && d <= float(3 * g.dx) * (1 + 1e-5f);
    positive += ps.sign[p] > 0;
    EXPECT_EQ(ps.removed[p], 0);
  }
  std::printf("[seeding] %zu band cells, %zu particles, %.2f%% in [r_min, b_max], %.1f%% positive\n", bandCells, n,
              100.0 * inBand / n, 100.0 * positive / n);
  EXPECT_GE(inBand, std::size_t(0.99 * n));
  const double R = 0.25, b = 3 * g.dx, outer = std::pow(R + b, 3) - std::pow(R, 3),
               inner = std::pow(R, 3) - std::pow(R - b, 3);
  EXPECT_NEAR(double(positive) / n, outer / (outer + inner), 0.03);
}

// The batched RK3 advection (shared stencils, SIMD-friendly loops) gives the bits of the plain RK3 over
// sampleMacVelocity's per-component trilinear stencils, including particles beyond the faces' box
// (clamped) and a grid one cell thick (no upper neighbour on that axis), and for a count that is not a
// multiple of the batch.
TEST(ParticleAdvection, BatchedRk3MatchesThePlainPerComponentRk3Exactly) {
  for (int thin = 0; thin < 2; ++thin) {
    GridShape g;
    g.nx = 13; g.ny = thin ? 1 : 11; g.nz = 9; g.dx = 0.1;
    g.origin = Vec3d(-0.4, 0.2, 0.05);
    Array3f u, v, w;
    fillMac(g, u, v, w, [&](const Vec3d& p) {
      return Vec3d(std::sin(3 * p.y()) + p.z(), std::cos(2 * p.x()) - 0.5, 0.7 * p.x() * p.y() + 0.2);
    });
    ParticleSet ps;
    ps.resize(1000 + 7);
    for (std::size_t p = 0; p < ps.size(); ++p) {
      // Points in a box a cell larger than the domain on every side.
      ps.position[p].x() = float(g.origin.x() + g.dx * (-1 + (g.nx + 2) * particleRandom(1, 2, p, 0, 0)));
      ps.position[p].y() = float(g.origin.y() + g.dx * (-1 + (g.ny + 2) * particleRandom(1, 2, p, 0, 1)));
      ps.position[p].z() = float(g.origin.z() + g.dx * (-1 + (g.nz + 2) * particleRandom(1, 2, p, 0, 2)));
    }
    ParticleSet ref = ps;
    const double dt = 0.07;
    advectParticles(g, u, v, w, dt, ps);
    const float ox = float(g.origin.x()), oy = float(g.origin.y()), oz = float(g.origin.z());
    const float invDx = float(1.0 / g.dx), dx = float(g.dx), c = float(dt / g.dx);
    const SampleLayout lu = SampleLayout::xFaces(u), lv = SampleLayout::yFaces(v), lw = SampleLayout::zFaces(w);
    auto vel = [&](const Vec3f& X) {
      return Vec3f(c * sampleIndex(u, lu, X.x(), X.y(), X.z()), c * sampleIndex(v, lv, X.x(), X.y(), X.z()),
                   c * sampleIndex(w, lw, X.x(), X.y(), X.z()));
    };
    for (std::size_t p = 0; p < ref.size(); ++p) {
      const Vec3f X((ref.position[p].x() - ox) * invDx, (ref.position[p].y() - oy) * invDx,
                    (ref.position[p].z() - oz) * invDx);
      const Vec3f X1 = X + vel(X);
      const Vec3f X2 = 0.75f * X + 0.25f * (X1 + vel(X1));
      const Vec3f X3 = (1.f / 3.f) * X + (2.f / 3.f) * (X2 + vel(X2));
      ASSERT_EQ(ps.position[p].x(), ox + dx * X3.x()) << p;
      ASSERT_EQ(ps.position[p].y(), oy + dx * X3.y()) << p;
      ASSERT_EQ(ps.position[p].z(), oz + dx * X3.z()) << p;
    }
  }
}

// ---------------------------------------------------------------------------------------------------------
// Error correction: a sphere's level set shrunk by 0.8 dx inside the particles' band; the positive
// particles are fine, the negative ones near the old surface have escaped and push the surface back out.

TEST(ParticleCorrection, EscapedParticlesRestoreAShrunkSphere) {
  GridShape g;
  g.nx = g.ny = g.nz = 32; g.dx = 1.0 / 32;
  const Vec3d c(0.5, 0.52, 0.49);
  const double R = 0.3;
  Array3f phi;
  fill(g, phi, [&](const Vec3d& p) { return (p - c).norm() - R; });
  ParticleLevelSetOptions opt;
  opt.particlesPerCell = 16;
  ParticleWorkspace ws;
  ParticleSet ps;
  seedParticles(g, phi, opt, ps, ws);
  Array3f shrunk;
  fill(g, shrunk, [&](const Vec3d& p) { return (p - c).norm() - (R - 0.8 * g.dx); });
  const std::size_t escaped = correctLevelSet(g, opt, ps, shrunk, ws);
  // Mean |phi - exact| over the cells next to the true surface, before and after.
  auto err = [&](const Array3f& a) {
    double s = 0;
    int n = 0;
    for (int k = 0; k < g.nz; ++k)
      for (int j = 0; j < g.ny; ++j)
        for (int i = 0; i < g.nx; ++i) {
          const double d = (g.cellCenter(i, j, k) - c).norm() - R;
          if (std::abs(d) > g.dx) continue;
          s += std::abs(a(i, j, k) - d);
          ++n;
        }
    return s / n;
  };
  Array3f shrunk0;
  fill(g, shrunk0, [&](const Vec3d& p) { return (p - c).norm() - (R - 0.8 * g.dx); });
  const double e0 = err(shrunk0), e1 = err(shrunk);
  std::printf("[correction] %zu escaped, mean interface error %.3f dx -> %.3f dx\n", escaped, e0 / g.dx, e1 / g.dx);
  EXPECT_GT(escaped, 0u);
  EXPECT_LT(e1, 0.4 * e0);
  // Only negative particles escaped, so phi can only have decreased.
  for (std::size_t i = 0; i < phi.size(); ++i) ASSERT_LE(shrunk.data[i], shrunk0.data[i]);
}

// ---------------------------------------------------------------------------------------------------------
// Zalesak's slotted disk (Enright et al. 2002 section 5.1), the setup of tests/levelset/evolve_test.cpp.

ShapeDef slottedDisk() {
  ShapeDef disk;
  disk.kind = ShapeKind::Cylinder;
  disk.center = Vec3d(50, 75, 1.5);
  disk.axis = Vec3d::UnitZ();
  disk.radius = 15;
  disk.halfHeight = 100;
  ShapeDef slot;
  slot.kind = ShapeKind::Box;
  slot.center = Vec3d(50, 60 + 12.5 - 0.5 * 2.5, 1.5);
  slot.halfExtents = Vec3d(2.5, 13.75, 200);
  ShapeDef s;
  s.kind = ShapeKind::Difference;
  s.children = {disk, slot};
  return s;
}

double sliceArea(const Array3f& phi, double dx, int k) {
  double a = 0;
  for (int j = 0; j < phi.ny; ++j)
    for (int i = 0; i < phi.nx; ++i) a += std::clamp(0.5 - phi(i, j, k) / dx, 0.0, 1.0);
  return a * dx * dx;
}

struct ZalesakResult {
  double areaChange = 0;
  int flipped = 0;
  std::size_t particles = 0, escaped = 0, removed = 0;
};

ZalesakResult runZalesak(int particlesPerCell) {
  GridShape g;
  g.nx = g.ny = 100; g.nz = 3; g.dx = 1.0;
  Array3f phi, u, v, w;
  fill(g, phi, [&](const Vec3d& p) { return signedDistance(slottedDisk(), p); });
  ReinitWorkspace rws;
  reinitialize(g, phi, 100, rws, 10);
  const Array3f phi0 = phi;
  const double omega = 2 * std::numbers::pi / 628.0;
  fillMac(g, u, v, w, [&](const Vec3d& p) { return Vec3d(-omega * (p.y() - 50), omega * (p.x() - 50), 0); });
  LevelSetWorkspace ws;
  ParticleLevelSetOptions opt;
  opt.particlesPerCell = particlesPerCell;
  ParticleWorkspace pws;
  ParticleSet ps;
  PdeReinitOptions reinitOpt;
  reinitOpt.bandCells = 6;  // measured: band 5 gives -0.18%, 10 iterations of band 4 -0.62%
  ZalesakResult res;
  res.particles = seedParticles(g, phi, opt, ps, pws);
  const int frames = 50, particleSteps = 6;  // about one cell of motion per particle step
  const double dt = 628.0 / frames;
  for (int f = 0; f < frames; ++f) {
    advectLevelSet(g, u, v, w, dt, phi, ws, 0.5);
    for (int s = 0; s < particleSteps; ++s) advectParticles(g, u, v, w, dt / particleSteps, ps);
    // Enright section 3.3: correct, reinitialize, correct again, then adjust the radii. The PDE
    // reinitialization (Russo-Smereka sub-cell fix) is used: measured -0.08% area with it, -1.9% with the
    // first-order fast sweeping of reinit.h (which moves the interface cells' values each frame) and
    // -1.0% with no reinitialization at all (the radii and escape test assume a distance).
    res.escaped += correctLevelSet(g, opt, ps, phi, pws);
    reinitializePde(g, phi, ws, reinitOpt);
    res.escaped += correctLevelSet(g, opt, ps, phi, pws);
    res.removed += adjustParticleRadii(g, phi, opt, ps);
  }
  const double a0 = sliceArea(phi0, g.dx, 1), a1 = sliceArea(phi, g.dx, 1);
  res.areaChange = (a1 - a0) / a0;
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) res.flipped += (phi0(i, j, 1) < 0) != (phi(i, j, 1) < 0);
  return res;
}

// Enright eq. 3.3 on a flat surface (phi exact, y - 1/2): every particle takes r = clamp(s phi, r_min,
// r_max), so those on the wrong side take r_min and keep correcting the level set wherever they escaped by
// more than it; removal then needs 1.5 r_min = 0.15 dx of penetration. Before, escaped particles kept
// their radius (0.4 dx here): none of these three was removed (that needed 0.6 dx) and the two shallow
// ones stopped correcting phi.
TEST(ParticleCorrection, EscapedParticlesTakeTheMinimumRadiusAndLeaveBeyondOneAndAHalfOfIt) {
  GridShape g;
  g.nx = g.ny = g.nz = 16; g.dx = 1.0 / 16;
  Array3f phi;
  fill(g, phi, [](const Vec3d& p) { return p.y() - 0.5; });
  const ParticleLevelSetOptions opt;  // r in [0.1, 0.5] dx, removal beyond 1.5 r
  ParticleSet ps;
  // Negative (liquid) particles: above the surface by 0.05, 0.12 and 0.2 dx (escaped), below it by 0.3
  // and 0.8 dx (on their side).
  const double heights[] = {0.05, 0.12, 0.2, -0.3, -0.8};
  ps.resize(std::size(heights));
  for (std::size_t q = 0; q < ps.size(); ++q) {
    ps.position[q].x() = ps.position[q].z() = float(0.3 + 0.1 * q);
    ps.position[q].y() = float(0.5 + heights[q] * g.dx);
    ps.radius[q] = float(0.4 * g.dx);
    ps.sign[q] = -1;
  }
  const std::size_t removed = adjustParticleRadii(g, phi, opt, ps);
  const float expected[] = {0.1f, 0.1f, 0.1f, 0.3f, 0.5f};
  for (std::size_t q = 0; q < ps.size(); ++q)
    EXPECT_NEAR(ps.radius[q] / g.dx, expected[q], 1e-5) << "particle " << q;
  EXPECT_EQ(removed, 1u);
  EXPECT_EQ(ps.removed[0], 0);
  EXPECT_EQ(ps.removed[1], 0);
  EXPECT_EQ(ps.removed[2], 1);
  EXPECT_EQ(ps.removed[3], 0);
  // With r_min the particle 0.12 dx out is escaped (s phi < -r) and takes part in the next correction;
  // with its old 0.4 dx it was not. The one 0.05 dx out lies within its radius: not escaped.
  Array3f corrected = phi;
  ParticleWorkspace ws;
  EXPECT_EQ(correctLevelSet(g, opt, ps, corrected, ws), 1u);
}

// A film 0.3 dx thick on the floor (phi_0 = 0.2 dx at the first cell centres): its negative particles lie
// below those centres. phi continued linearly to the wall puts them inside the film at their true depth, so
// they keep radii from their distance and stay (the reinitialization holds the film: linearGhosts); held
// constant below the centres it read 0.2 dx at every one of them, and all of them left as spray. The same at
// the ceiling, and a liquid particle in a dry wall cell is still outside.
TEST(ParticleCorrection, ParticlesInAFilmThinnerThanHalfACellOnAWallStayInIt) {
  GridShape g;
  g.nx = g.ny = g.nz = 16; g.dx = 1.0 / 16;
  const double t = 0.3 * g.dx, top = g.ny * g.dx;
  for (const bool ceiling : {false, true}) {
    Array3f phi;
    fill(g, phi, [&](const Vec3d& p) { return ceiling ? (top - p.y()) - t : p.y() - t; });
    const ParticleLevelSetOptions opt;
    ParticleSet ps;
    const double depths[] = {0.02, 0.1, 0.15, 0.25};  // dx from the wall, all inside the film
    ps.resize(std::size(depths) + 1);
    for (std::size_t q = 0; q < ps.size(); ++q) {
      const double d = q < std::size(depths) ? depths[q] * g.dx : 0.1 * g.dx;
      ps.position[q].x() = float(q < std::size(depths) ? 0.3 + 0.1 * q : 0.9);
      ps.position[q].z() = 0.5f;
      ps.position[q].y() = float(ceiling ? top - d : d);
      ps.radius[q] = float(0.1 * g.dx);
      ps.sign[q] = -1;
    }
    // The last particle: 0.1 dx from the wall where the floor is dry (phi = 1.2 dx above the film's edge).
    for (int k = 0; k < g.nz; ++k)
      for (int j = 0; j < g.ny; ++j)
        for (int i = 13; i < g.nx; ++i) phi(i, j, k) = float((i - 12.5) * g.dx + std::abs(phi(i, j, k)));
    const std::size_t removed = adjustParticleRadii(g, phi, opt, ps);
    for (std::size_t q = 0; q < std::size(depths); ++q) {
      const double inside = t - depths[q] * g.dx;  // the particle's distance below the film's surface
      EXPECT_NEAR(ps.radius[q], std::clamp(inside, 0.1 * g.dx, 0.5 * g.dx), 1e-6) << q << (ceiling ? " ceiling" : " floor");
      EXPECT_EQ(ps.removed[q], 0) << q;
    }
    EXPECT_EQ(ps.removed[std::size(depths)], 1) << "the particle in the dry wall cell";
    EXPECT_EQ(removed, 1u);
  }
}

// Air particles trapped in the liquid (two surfaces merged over them, as a breaking wave closes over the
// film it runs onto) carve a sub-cell bubble at the first correction. With Enright's radius rule (eq. 3.3)
// they then take r_min, being on the wrong side of what the grid holds there, and are removed as escaped
// within the next steps: the carving stops by itself. (When escaped particles kept their radius, each went on
// carving a bubble of r_max at every correction until markParticlesInLocalMaxima, after PhysBAM's
// Delete_Particles_In_Local_Maximum_Phi_Cells, found it.) The local-maximum deletion, run after the radii
// as in PhysBAM, must not take any of the seeded particles, and adds nothing here.
TEST(ParticleCorrection, TrappedAirParticlesShrinkLeaveAndStopCarvingTheLiquid) {
  GridShape g;
  g.nx = g.ny = g.nz = 24; g.dx = 1.0 / 24;
  auto pool = [&](const Vec3d& p) { return p.y() - 0.5; };
  ParticleLevelSetOptions opt;
  opt.particlesPerCell = 16;
  // A slow uniform drift along x (the pool is invariant under it): the WENO5 advection smooths what
  // the particles carved, as in a flow.
  Array3f u, v, w;
  fillMac(g, u, v, w, [](const Vec3d&) { return Vec3d(0.3, 0, 0); });
  const double dt = 0.5 * g.dx / 0.3 / 2;  // a quarter cell per step
  double loss[2] = {0, 0}, final[2] = {0, 0};
  std::size_t marked = 0, trapped = 0, left[2] = {0, 0};
  for (int del = 0; del < 2; ++del) {
    Array3f phi;
    fill(g, phi, pool);
    const double v0 = levelSetVolume(g, phi);
    ParticleWorkspace ws;
    LevelSetWorkspace lws;
    ParticleSet ps;
    seedParticles(g, phi, opt, ps, ws);
    // 27 positive particles deep in the liquid (3.5 to 7.5 dx below the surface, two cells apart), near
    // cell centres, at the largest radius.
    const std::size_t n0 = ps.size();
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b)
        for (int c = 0; c < 3; ++c) {
          const Vec3d x = g.cellCenter(5 + 6 * a, 4 + 2 * c, 5 + 6 * b) + Vec3d(0.1, -0.05, 0.08) * g.dx;
          ps.resize(ps.size() + 1);
          const std::size_t q = ps.size() - 1;
          ps.position[q].x() = float(x.x()); ps.position[q].y() = float(x.y()); ps.position[q].z() = float(x.z());
          ps.radius[q] = float(opt.maxRadiusCells * g.dx);
          ps.sign[q] = 1;
          ps.removed[q] = 0;
        }
    trapped = ps.size() - n0;
    PdeReinitOptions ro;
    ro.bandCells = 6;
    ro.iterations = 8;
    ro.narrowBand = true;
    for (int step = 0; step < 24; ++step) {
      advectLevelSet(g, u, v, w, dt, phi, lws);
      advectParticles(g, u, v, w, dt, ps);
      correctLevelSet(g, opt, ps, phi, ws);
      reinitializePde(g, phi, lws, ro);
      correctLevelSet(g, opt, ps, phi, ws);
      adjustParticleRadii(g, phi, opt, ps);
      // The deficit while the pockets last (the pool itself is steady under the drift).
      loss[del] += (1 - levelSetVolume(g, phi) / v0) / 24;
      if (del) {
        const std::size_t m = markParticlesInLocalMaxima(g, phi, +1, ps);
        if (step == 0) {
          marked = m;
          // Exactly the trapped ones (appended last), none of the seeded ones.
          for (std::size_t q = 0; q < n0; ++q) ASSERT_EQ(ps.removed[q], 0) << "seeded particle " << q;
        }
      }
      if (step == 23)
        for (std::size_t q = n0; q < ps.size(); ++q) left[del] += ps.sign[q] > 0 && ps.removed[q] == 0 && q >= n0;
      if (del) compactRemovedParticles(ps);
    }
    final[del] = 1 - levelSetVolume(g, phi) / v0;
  }
  std::printf("[trapped air] %zu particles; still in the set after 24 steps %zu (radius rule alone) / %zu (with "
              "the local-maximum deletion, %zu found at the first step); pool volume deficit averaged over 24 steps "
              "%.3f%% / %.3f%%; at the end %.4f%% / %.4f%%\n", trapped, left[0], left[1], marked, 100 * loss[0],
              100 * loss[1], 100 * final[0], 100 * final[1]);
  EXPECT_EQ(left[0], 0u);
  EXPECT_EQ(left[1], 0u);
  // The carving stops: the first step's bubbles, closed again by the advection and reinitialization.
  EXPECT_LT(loss[0], 2e-3);
  EXPECT_LE(loss[1], loss[0] * (1 + 1e-6));
  EXPECT_LT(std::abs(final[0]), 1e-4);
  EXPECT_LT(std::abs(final[1]), 1e-4);
}

// The plain level set on the same disk, grid and steps is LevelSetAdvection.ZalesakDiskAfterOneRevolution
// (tests/levelset/evolve_test.cpp): measured -0.96% area, 34 cells flipped. It is not run again here; the
// particles must keep the area within 0.3%, under a third of that loss.
TEST(ParticleLevelSet, ZalesakDiskKeepsMoreAreaThanThePlainLevelSet) {
  const ZalesakResult pls = runZalesak(64);
  std::printf("[zalesak] particles (%zu, 64 per band cell): area change %+.3f%%, %d cells flipped, %zu escapes "
              "corrected, %zu removed (plain level set: -0.96%%, 34 flipped)\n", pls.particles, 100 * pls.areaChange,
              pls.flipped, pls.escaped, pls.removed);
  EXPECT_LT(std::abs(pls.areaChange), 0.003);
  EXPECT_GT(pls.escaped, 0u);  // the particles did correct the level set
}

// ---------------------------------------------------------------------------------------------------------
// Determinism: seeding, advection, correction, radius adjustment and reseeding give the same bits at 1
// and 2 threads.

TEST(ParticleLevelSet, BitIdenticalAtOneAndTwoThreads) {
  GridShape g;
  g.nx = 30; g.ny = 27; g.nz = 25; g.dx = 0.04;
  const Vec3d c(0.6, 0.55, 0.5);
  Array3f phi0, u, v, w;
  fill(g, phi0, [&](const Vec3d& p) { return (p - c).norm() - 0.3; });
  fillMac(g, u, v, w, [&](const Vec3d& p) { return Vec3d(-(p.y() - 0.5), p.x() - 0.5 + 0.2 * p.z(), 0.3); });
  struct Out { ParticleSet ps; Array3f phi; std::size_t escaped = 0; ReseedStats rs; };
  auto run = [&](int threads) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
    Out o;
    o.phi = phi0;
    ParticleLevelSetOptions opt;
    opt.particlesPerCell = 24;
    ParticleWorkspace ws;
    LevelSetWorkspace lws;
    seedParticles(g, o.phi, opt, o.ps, ws);
    for (int s = 0; s < 4; ++s) {
      advectLevelSet(g, u, v, w, 0.05, o.phi, lws);
      advectParticles(g, u, v, w, 0.05, o.ps);
      evolveNormalSpeed(g, -0.5f * float(g.dx / 0.05), 0.05, o.phi, lws);  // shrink by 0.5 dx: escapes
      o.escaped += correctLevelSet(g, opt, o.ps, o.phi, ws);
      adjustParticleRadii(g, o.phi, opt, o.ps);
    }
    o.rs = reseedParticles(g, o.phi, opt, 1, o.ps, ws);
    return o;
  };
  const Out a = run(1), b = run(2);
  std::printf("[determinism] %zu particles, %zu escapes, reseed -%zu +%zu\n", a.ps.size(), a.escaped, a.rs.deleted,
              a.rs.added);
  EXPECT_GT(a.escaped, 0u);
  EXPECT_EQ(a.phi.data, b.phi.data);
  EXPECT_EQ(a.ps.position, b.ps.position);
  EXPECT_EQ(a.ps.radius, b.ps.radius);
  EXPECT_EQ(a.ps.sign, b.ps.sign);
  EXPECT_EQ(a.ps.removed, b.ps.removed);
}

// Reseeding (Enright et al. 2002 section 3.4) leaves exactly particlesPerCell non-removed particles in
// every band cell of the new level set and at most that many anywhere else: it deletes particles far
// from the interface and the surplus of an overfull cell, refills underfull band cells, and keeps
// removed ones. Attraction is off so that every particle stays in the cell that drew it and the count
// per cell is exact.
TEST(ParticleReseeding, DeletesFarAndOverfullAndRefills) {
  GridShape g;
  g.nx = g.ny = g.nz = 20; g.dx = 0.05;
  const Vec3d c(0.5, 0.5, 0.5);
  Array3f phi;
  fill(g, phi, [&](const Vec3d& p) { return (p - c).norm() - 0.3; });
  ParticleLevelSetOptions opt;
  opt.particlesPerCell = 8;
  opt.attractionIterations = 0;
  ParticleWorkspace ws;
  ParticleSet ps;
  seedParticles(g, phi, opt, ps, ws);
  // The sphere moves by 2 dx in x: particles on one side fall far outside the new band.
  Array3f moved;
  fill(g, moved, [&](const Vec3d& p) { return (p - c - Vec3d(2 * g.dx, 0, 0)).norm() - 0.3; });
  ps.removed[0] = 1;  // a removed particle survives reseeding
  const float x0 = ps.position[0].x();
  // Make one band cell of the new level set overfull: 5 extra copies of a particle of cell (12, 10, 15),
  // just inside the moved sphere's +z side (phi = -0.023 at its centre).
  auto cellOf = [&](std::size_t p) {
    const Vec3d X = toIndexSpace(g, ps.position[p].cast<double>());
    return Vec3i(int(std::floor(X.x())), int(std::floor(X.y())), int(std::floor(X.z())));
  };
  const Vec3i full(12, 10, 15);
  ASSERT_LT(std::abs(moved(full.x(), full.y(), full.z())), float(3 * g.dx));
  std::size_t src = ps.size();
  for (std::size_t p = 1; p < ps.size(); ++p)
    if (cellOf(p) == full) { src = p; break; }
  ASSERT_LT(src, ps.size());
  for (int k = 0; k < 5; ++k) {
    const std::size_t q = ps.size();
    ps.resize(q + 1);
    ps.position[q] = ps.position[src];
    ps.radius[q] = ps.radius[src]; ps.sign[q] = ps.sign[src]; ps.removed[q] = 0;
  }
  const std::size_t before = ps.size();
  const ReseedStats st = reseedParticles(g, moved, opt, 1, ps, ws);
  std::printf("[reseed] %zu -> %zu particles (-%zu +%zu)\n", before, ps.size(), st.deleted, st.added);
  EXPECT_EQ(ps.size(), before - st.deleted + st.added);
  EXPECT_GT(st.deleted, 5u);
  EXPECT_GT(st.added, 0u);
  EXPECT_EQ(ps.removed[0], 1);
  EXPECT_EQ(ps.position[0].x(), x0);
  // The survivors come first (stable compaction), each within b_max + r_max = 3.5 dx of the interface on its
  // side; the new ones follow. A new particle drawn in a band cell's corner may lie beyond 3.5 dx (the cell
  // centre is within 3 dx, the corner up to 0.87 dx further): the next reseeding replaces it.
  const std::size_t survivors = before - st.deleted;
  std::size_t farNew = 0;
  Array3<int> count;
  count.resize(g.nx, g.ny, g.nz, 0);
  for (std::size_t p = 0; p < ps.size(); ++p) {
    if (ps.removed[p]) continue;
    const Vec3i q = cellOf(p);
    ++count(q.x(), q.y(), q.z());
    const float d = ps.sign[p] * phiAt(g, moved, ps, p);
    if (p < survivors)
      EXPECT_LE(d, float(3.5 * g.dx) * (1 + 1e-5f));
    else
      farNew += d > float(3.5 * g.dx);
  }
  std::size_t bandCells = 0, wrong = 0;
  for (std::size_t cidx = 0; cidx < moved.size(); ++cidx) {
    const bool band = std::abs(moved.data[cidx]) < float(3 * g.dx);
    bandCells += band;
    const bool ok = band ? count.data[cidx] == opt.particlesPerCell : count.data[cidx] <= opt.particlesPerCell;
    if (!ok && wrong++ < 5)
      ADD_FAILURE() << "cell " << cidx << (band ? " (band)" : " (outside the band)") << " holds " << count.data[cidx]
                    << " particles, expected " << (band ? "exactly " : "at most ") << opt.particlesPerCell;
  }
  std::printf("[reseed] %zu band cells, %zu with a wrong count; the overfull cell holds %d\n", bandCells, wrong,
              count(full.x(), full.y(), full.z()));
  EXPECT_EQ(wrong, 0u);
  EXPECT_EQ(count(full.x(), full.y(), full.z()), opt.particlesPerCell);
  // A second reseeding of the reseeded set only replaces the new particles that lie beyond 3.5 dx: every
  // band cell is full, nothing else is far.
  const ReseedStats st2 = reseedParticles(g, moved, opt, 2, ps, ws);
  std::printf("[reseed] again: -%zu +%zu (%zu new particles beyond 3.5 dx)\n", st2.deleted, st2.added, farNew);
  EXPECT_EQ(st2.deleted, farNew);
  EXPECT_EQ(st2.added, st2.deleted);
}

}  // namespace
}  // namespace mb
