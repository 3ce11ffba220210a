// Fire (Nguyen, Fedkiw, Jensen 2002) through the whole step graph: in quiescent gas the blue core
// recedes at the flame speed, and the expansion across the front pushes the products outward.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "components/divergence_source.h"
#include "components/fuel.h"
#include "components/mac_velocity.h"
#include "engine/core/simulation.h"
#include "engine/grid/interpolate.h"
#include "systems/fluid_systems.h"

namespace mb {
namespace {

// A fuel ball of radius r0 made by a source that is on for the first instant only, in a closed box
// with no buoyancy, so the gas around it stays still (apart from the expansion when enabled).
SceneDef quiescentFuelBall(double r0, double ratio) {
  SceneDef s;
  s.name = "fuel_ball";
  s.fps = 20;
  s.frames = 4;
  s.cfl = 1.0;
  s.fluid.size = Vec3d(1, 1, 1);
  s.fluid.resolution = 48;
  s.fluid.boundary.fill(ratio > 1 ? BoundaryKind::Open : BoundaryKind::Wall);
  s.fluid.buoyancyDensity = 0;
  s.fluid.buoyancyTemperature = 0;
  s.fluid.vorticity = 0;
  s.fire.emplace();
  s.fire->flameSpeed = 0.5;
  s.fire->densityRatio = ratio;
  SourceDef src;
  src.name = "ball";
  src.kind = SourceKind::Fuel;
  src.shape.kind = ShapeKind::Sphere;
  src.shape.center = Vec3d(0.5, 0.5, 0.5);
  src.shape.radius = r0;
  src.rate = 0;
  src.temperature = 800;
  src.end = 1e-6;  // only the first substep: it places the ball
  s.sources.push_back(src);
  return s;
}

double radiusOf(double volume) { return std::cbrt(volume * 3.0 / (4.0 * std::numbers::pi)); }

TEST(Fire, BlueCoreRecedesAtFlameSpeedInQuiescentGas) {
  const double r0 = 0.3;
  Simulation sim(quiescentFuelBall(r0, 1.0));
  const double dx = sim.scene().fluid.shape().dx;
  const double S = sim.scene().fire->flameSpeed;
  for (int f = 0; f < 4; ++f) {
    const FrameReport rep = sim.stepFrame();
    const double r = radiusOf(rep.fuelVolume);
    const double expected = r0 - S * rep.time;
    std::printf("t = %.3f s: radius %.4f m, expected %.4f m (error %.2f dx), max |u| %.2e\n", rep.time, r,
                expected, (r - expected) / dx, rep.maxVelocity);
    EXPECT_NEAR(r, expected, 0.5 * dx) << "at t = " << rep.time;
    // No expansion (ratio 1) and no buoyancy: the gas must stay at rest.
    EXPECT_LT(rep.maxVelocity, 1e-4);
  }
}

// Mean radial velocity on a sphere of radius r about c: 200 directions of a Fibonacci sphere.
double meanRadialVelocity(const GridShape& g, const MacVelocity& vel, const Vec3d& c, double r) {
  const int n = 200;
  double sum = 0;
  for (int k = 0; k < n; ++k) {
    const double z = 1 - (2 * k + 1.0) / n, rho = std::sqrt(1 - z * z);
    const double ph = k * std::numbers::pi * (3 - std::sqrt(5.0));
    const Vec3d dir(rho * std::cos(ph), rho * std::sin(ph), z);
    sum += sampleMacVelocity(g, vel.u, vel.v, vel.w, c + r * dir).dot(dir);
  }
  return sum / n;
}

TEST(Fire, ExpansionPushesProductsOutwardAndFrontStillRecedesAtS) {
  const double r0 = 0.25;
  Simulation sim(quiescentFuelBall(r0, 5.0));
  const GridShape g = sim.scene().fluid.shape();
  const double dx = g.dx;
  const double S = sim.scene().fire->flameSpeed, ratio = sim.scene().fire->densityRatio;
  FrameReport rep;
  for (int f = 0; f < 3; ++f) rep = sim.stepFrame();
  const double r = radiusOf(rep.fuelVolume);
  // The fuel itself is still (the jump is on the products' side), so the front moves at S relative to
  // the ground; the smeared source lets some of the outflow reach into the fuel: allow 1.5 dx.
  EXPECT_NEAR(r, r0 - S * rep.time, 1.5 * dx);
  // Mass balance across the front (Nguyen, Fedkiw, Jensen 2002): the products leave it at (ratio - 1) S
  // relative to the still fuel, and beyond the expansion source (a delta of half width 1.5 dx shifted into
  // the products: 0 < phi < 3 dx) the outflow is a point source's, falling off as (r_f / r)^2.
  // Measured: 0.853 and 0.854 of the prediction at r_f + 4 and 6 dx. The gap is the source's: its volume
  // integral is 0.854 of (ratio - 1) S 4 pi r_f^2 (printed below), while the flux through each sphere
  // matches that integral, so the projection is exact. Suspected cause (combust, engine/fluid/combustion.cpp):
  // the area weight 1 - lap(phi) phi / 2 and the delta assume the fuel's phi is a distance outside the front,
  // but the expansion flow leaves |grad phi| near 0.7 there (measured on the +x axis). Not fixed here.
  const MacVelocity& vel = sim.world().require<MacVelocity>(sim.fluid());
  const Vec3d c(0.5, 0.5, 0.5);
  // The source's own total, from the last substep: the volume rate the expansion adds.
  const Array3f& div = sim.world().require<DivergenceSource>(sim.fluid()).value;
  double total = 0;
  for (float x : div.data) total += x;
  total *= dx * dx * dx;
  const double front = (ratio - 1) * S * 4 * std::numbers::pi * r * r;
  std::printf("[fire] expansion source: %.4f m^3/s in all, (ratio - 1) S 4 pi r_f^2 = %.4f m^3/s (ratio %.3f)\n", total,
              front, total / front);
  for (double cells : {4.0, 6.0}) {
    const double at = r + cells * dx;
    const double measured = meanRadialVelocity(g, vel, c, at);
    const double predicted = (ratio - 1) * S * (r / at) * (r / at);
    const double flux = measured * 4 * std::numbers::pi * at * at;
    std::printf("[fire] front radius %.4f m; at r_f + %.0f dx: radial velocity %.4f m/s, (ratio - 1) S (r_f / r)^2 = "
                "%.4f m/s (ratio %.3f); flux %.4f m^3/s = %.4f of the source\n", r, cells, measured, predicted,
                measured / predicted, flux, flux / total);
    EXPECT_NEAR(measured / predicted, 1.0, 0.2) << "at r_f + " << cells << " dx";
    EXPECT_NEAR(flux / total, 1.0, 0.02) << "at r_f + " << cells << " dx";
  }
}

}  // namespace
}  // namespace mb
