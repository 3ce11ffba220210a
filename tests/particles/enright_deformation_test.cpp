// Enright's 3D deformation test (Enright, Fedkiw, Ferziger, Mitchell 2002 section 5.4; LeVeque 1996): a
// sphere of radius 0.15 at (0.35, 0.35, 0.35) in the unit cube is stretched into a thin sheet by the
// deformation field and brought back by its time reversal at t = T = 3. The target is a volume
// change under 2% with particles at 100^3; the plain WENO5 level set, run beside it, loses far more.
// Band-limited level set advection and narrow-band reinitialization keep the 3D grid affordable.
//
// The size is fixed (32^3, 16 particles per band cell, 8 PDE reinitialization iterations per step): the
// bounds below are measured figures of exactly this case, and a test whose size the environment can
// change no longer checks them.
//
// This file runs the 32^3 case of the numerics tools (particle removal off); the 100^3 target runs
// through the engine with the shipped scene in tests/systems/liquid_test.cpp.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>

#include "engine/fluid/prescribed_velocity.h"
#include "engine/levelset/evolve.h"
#include "engine/particles/particle_level_set.h"
#include "tests/support/grid_fill.h"

namespace mb {
namespace {

double liquidVolume(const GridShape& g, const Array3f& phi) {
  double s = 0;
  for (float p : phi.data) s += std::clamp(0.5 - double(p) / g.dx, 0.0, 1.0);
  return s * g.dx * g.dx * g.dx;
}

struct EnrightResult {
  double volumeChange = 0, seconds = 0;
  std::size_t particles = 0, removed = 0;
};

EnrightResult runEnright(int n, bool particles, int ppc) {
  const auto t0 = std::chrono::steady_clock::now();
  GridShape g;
  g.nx = g.ny = g.nz = n;
  g.dx = 1.0 / n;
  const Vec3d c(0.35, 0.35, 0.35);
  const double R = 0.15, T = 3.0, band = 6.0;
  Array3f phi, u, v, w;
  test::fill(g, phi, [&](const Vec3d& p) { return std::clamp((p - c).norm() - R, -band * g.dx, band * g.dx); });
  const double v0 = liquidVolume(g, phi);
  LevelSetWorkspace lws;
  PdeReinitOptions ro;
  ro.bandCells = int(band);  // session 1: PDE reinitialization with band 6 between the corrections
  ro.narrowBand = true;
  // A step moves the interface half a cell, so a few iterations per step keep it a distance near the
  // interface (measured at 32^3 in an earlier setup that removed particles: -78% with 8, -75% with the default 33,
  // at a quarter of the cost).
  ro.iterations = 8;
  ParticleLevelSetOptions opt;
  opt.particlesPerCell = ppc;
  // The validation mode keeps escaped particles: they stay (at r_min) and keep correcting the level set
  // when the sheet comes back, as in PhysBAM's particle level set, whose radius adjustment never removes
  // (removal into spray is a separate step of its liquid examples). Measured at 32^3: -14% with this,
  // -75% when particles escaped by 1.5 r are removed (about 20% of them were).
  opt.removeFactor = std::numeric_limits<double>::infinity();
  ParticleWorkspace pws;
  ParticleSet ps;
  EnrightResult res;
  if (particles) seedParticles(g, phi, opt, ps, pws);
  // The field is u0(x) cos(pi t / T): its trajectories are those of u0 in the time tau = (T / pi)
  // sin(pi t / T), which runs 0 -> T/pi -> 0 over the period. Stepping uniformly in tau (forward with
  // u0, back with -u0) integrates the time dependence exactly and makes the reversal exact in time, so
  // what remains is the spatial error of the level set and the particles. A step moves the fastest point
  // (|u0| <= 2) half a cell, about Enright's CFL, and each step is followed by the correction.
  Array3f ub, vb, wb;
  fillDeformation(g, 0.0, T, u, v, w);
  fillDeformation(g, T, T, ub, vb, wb);  // cos(pi) = -1: the reversed field
  const double tauMax = T / std::numbers::pi;
  const int half = int(std::ceil(tauMax / (0.25 * g.dx)));
  const double dtau = tauMax / half;
  for (int s = 0; s < 2 * half; ++s) {
    const bool forward = s < half;
    const Array3f& fu = forward ? u : ub;
    const Array3f& fv = forward ? v : vb;
    const Array3f& fw = forward ? w : wb;
    advectLevelSetBand(g, fu, fv, fw, dtau, phi, lws, band, 0.5);
    if (particles) {
      advectParticles(g, fu, fv, fw, dtau, ps);
      correctLevelSet(g, opt, ps, phi, pws);
    }
    reinitializePde(g, phi, lws, ro);
    if (particles) {
      correctLevelSet(g, opt, ps, phi, pws);
      res.removed += adjustParticleRadii(g, phi, opt, ps);
      // Enright section 3.4: reseed periodically, as the stretched sheet leaves band cells underfilled.
      if (s % 20 == 19 && s + 1 < 2 * half) reseedParticles(g, phi, opt, std::uint64_t(s + 1), ps, pws);
    }
  }
  res.volumeChange = (liquidVolume(g, phi) - v0) / v0;
  res.particles = ps.size();
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

void runAndPrint(int n, int ppc, EnrightResult& plain, EnrightResult& pls) {
  plain = runEnright(n, false, 0);
  std::printf("[enright] %d^3, plain level set: volume change %+.2f%% (%.1f s)\n", n, 100 * plain.volumeChange,
              plain.seconds);
  pls = runEnright(n, true, ppc);
  std::printf("[enright] %d^3, particle level set (%d per band cell, %zu particles at the end): volume change "
              "%+.2f%% (%.1f s)\n",
              n, ppc, pls.particles, 100 * pls.volumeChange, pls.seconds);
}

// The coarse run the suite can afford: at 32^3 the sheet is far below the grid (the plain level set
// loses more than half the sphere); the particles must keep most of what the grid loses. Measured:
// plain -55.25%, particles -14.41% (16 per band cell, 8 reinitialization iterations per step); the
// bounds leave about a tenth of the figure.
TEST(EnrightDeformation, ParticlesKeepMostOfWhatThePlainLevelSetLosesAt32) {
  EnrightResult plain, pls;
  runAndPrint(32, 16, plain, pls);
  EXPECT_LT(plain.volumeChange, -0.45);
  EXPECT_LT(std::abs(pls.volumeChange), 0.16);
  EXPECT_LT(std::abs(pls.volumeChange), 0.3 * std::abs(plain.volumeChange));
}

}  // namespace
}  // namespace mb
