#include "engine/fluid/combustion.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "engine/core/parallel.h"
#include "engine/levelset/reinit.h"

namespace mb {

namespace {
constexpr std::size_t kSlabGrain = 1;
constexpr std::size_t kSumBlock = std::size_t(1) << 15;
constexpr double kPi = std::numbers::pi;

/// Cosine-smeared delta of half width eps (Osher & Fedkiw 2003 eq. 1.23); integrates to 1.
inline double smearedDelta(double phi, double eps) {
  if (phi <= -eps || phi >= eps) return 0.0;
  return (1.0 + std::cos(kPi * phi / eps)) / (2.0 * eps);
}

/// The argument of smaller magnitude when both have the same sign, else 0.
inline double minmod(double a, double b) {
  if (a * b <= 0) return 0.0;
  return std::abs(a) < std::abs(b) ? a : b;
}

}  // namespace

void advectFuel(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                AdvectionScheme scheme, const FireParams& p, const Array3f& phi, Array3f& phiOut, Array3f& scratch) {
  // Motion with the gas. Outside the domain there is no fuel: phi = +band.
  advectScalar(g, u, v, w, dt, scheme, phi, scratch, phiOut, float(p.bandWidth * g.dx));
  burnFuelFront(g, dt, p, scratch, phiOut);
}

void burnFuelFront(const GridShape& g, double dt, const FireParams& p, const Array3f& advected, Array3f& phiOut) {
  const Array3f& phi = advected;
  if (!phiOut.sameShape(phi)) phiOut.resize(phi.nx, phi.ny, phi.nz);
  // Normal burning: phi_t = S |grad phi|, Godunov upwind for phi_t + F |grad phi| = 0 with F = -S < 0:
  // |grad phi|^2 = sum over axes of min(D-, 0)^2 + max(D+, 0)^2 (Osher & Fedkiw 2003 eq. 6.4).
  const int nx = phi.nx, ny = phi.ny, nz = phi.nz;
  const double invDx = 1.0 / g.dx;
  const double sdt = p.flameSpeed * dt;
  const float* q = advected.ptr();
  float* o = phiOut.ptr();
  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * std::size_t(ny);
  parallelBlocks(std::size_t(nz), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < ny; ++j) {
        std::size_t idx = advected.index(0, j, k);
        for (int i = 0; i < nx; ++i, ++idx) {
          const double c = q[idx];
          // Second-order ENO one-sided differences (Osher & Fedkiw 2003 section 3.3): the first-order
          // ones err by O(dx/r) on a curved front, which makes a sphere burn ~6% too fast on its
          // diagonals at r = 10 dx. A missing neighbour (domain boundary) counts as equal (zero gradient);
          // where a second difference is missing the correction is dropped (first order).
          auto axis = [&](int a, int n, std::size_t s) {
            const bool hasM = a > 0, hasP = a < n - 1;
            const double qm = hasM ? q[idx - s] : c, qp = hasP ? q[idx + s] : c;
            const double d2c = (hasM && hasP) ? qp - 2.0 * c + qm : 0.0;  // times dx^2
            const double d2m = (a > 1) ? c - 2.0 * qm + q[idx - 2 * s] : d2c;
            const double d2p = (a < n - 2) ? q[idx + 2 * s] - 2.0 * qp + c : d2c;
            const double dm = ((c - qm) + 0.5 * minmod(d2c, d2m)) * invDx;
            const double dp = ((qp - c) - 0.5 * minmod(d2c, d2p)) * invDx;
            const double m = std::min(dm, 0.0), P = std::max(dp, 0.0);
            return m * m + P * P;
          };
          const double grad = std::sqrt(axis(i, nx, 1) + axis(j, ny, sy) + axis(k, nz, sz));
          o[idx] = float(c + sdt * grad);
        }
      }
  });
}

void combust(const GridShape& g, double dt, const FireParams& p, const Array3f& phi, Array3f& reaction,
             Array3f& temperature, Array3f& soot, Array3f& divergenceSource) {
  const int nx = phi.nx, ny = phi.ny, nz = phi.nz;
  const double Ta = p.ambientTemperature, Tm = p.maxTemperature, Ti = p.ignitionTemperature;
  const double span = std::max(Tm - Ta, 1e-9);
  const double a = p.coolingConstant / span;  // x_t = -a x^4 with x = (T - Ta)/(Tm - Ta)
  const double Yc = std::clamp(p.coolingStartY, 0.0, 1.0 - 1e-9);
  const double eps = p.bandWidth * g.dx;
  const double expansion = (p.densityRatio - 1.0) * p.flameSpeed;
  parallelBlocks(std::size_t(nz), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < ny; ++j)
        for (int i = 0; i < nx; ++i) {
          const double ph = phi(i, j, k);
          float& Y = reaction(i, j, k);
          double T = temperature(i, j, k);
          if (ph <= 0) {
            Y = 1.f;  // unburnt fuel
          } else if (Y <= 0.f && T <= Ta) {
            // Spent products at ambient (most of the grid): what the branch below gives them (Y = 0, no
            // soot, T = Ta), without its cube root.
            soot(i, j, k) += 0.0f;
            Y = 0.f;
            T = Ta;
          } else {
            const double y0 = std::clamp(double(Y), 0.0, 1.0);
            const double y1 = std::max(0.0, y0 - p.reactionRate * dt);
            soot(i, j, k) += float(p.sootYield * (y0 - y1));
            Y = float(y1);
            // Time of this substep spent below Yc, where the products cool (the rest is on the rising branch).
            double coolTime = dt;
            if (y0 > Yc) {
              // Rising branch of Nguyen's curve: T_ign at Y = 1 up to T_max at Y = Yc.
              const double yr = std::max(y1, Yc);
              T = std::max(T, Ti + (Tm - Ti) * (1.0 - yr) / (1.0 - Yc));
              const double timeToPeak = p.reactionRate > 0 ? (y0 - Yc) / p.reactionRate : dt;
              coolTime = std::max(0.0, dt - timeToPeak);
            }
            if (coolTime > 0) {
              // Radiative cooling, integrated exactly: x(t) = x0 / (1 + 3 a x0^3 t)^(1/3).
              const double x0 = std::clamp((T - Ta) / span, 0.0, 1.0);
              T = Ta + span * x0 / std::cbrt(1.0 + 3.0 * a * x0 * x0 * x0 * coolTime);
            }
          }
          temperature(i, j, k) = float(std::clamp(T, Ta, Tm));
          // The jump V_products - V_fuel = (ratio - 1) S belongs to the products' side: a delta centred
          // on the front would put half the expansion inside the fuel and push the blue core outward
          // at (ratio - 1) S / 2, so the front would grow instead of receding at S into still fuel.
          // The delta is therefore shifted one half width into the products (0 < phi < 2 eps), and
          // each cell is weighted by the ratio of the front's area to that of its own level set, so the
          // shifted shell's larger area adds no expansion.
          if (expansion != 0 && ph > 0 && ph < 2 * eps) {
            const double gm = levelSetGradient(phi, g.dx, i, j, k).norm();
            double lap = 0;
            if (i > 0 && i < nx - 1 && j > 0 && j < ny - 1 && k > 0 && k < nz - 1)
              lap = (double(phi(i + 1, j, k)) + phi(i - 1, j, k) + phi(i, j + 1, k) + phi(i, j - 1, k) +
                     phi(i, j, k + 1) + phi(i, j, k - 1) - 6.0 * ph) / (g.dx * g.dx);
            // kappa here is the curvature of the level set through this cell, at distance phi from the
            // front; the area of that level set relative to the front's is 1 / (1 - kappa phi / 2)^2
            // (exact for spheres, where kappa = 2 / (R + phi)).
            const double h = std::clamp(1.0 - 0.5 * lap * ph, 0.5, 1.5);
            divergenceSource(i, j, k) += float(expansion * smearedDelta(ph - eps, eps) * gm * h * h);
          }
        }
  });
}

double volumeIntegral(const GridShape& g, const Array3f& a) {
  const float* p = a.ptr();
  const double s = deterministicSum(a.size(), kSumBlock, [&](std::size_t b, std::size_t e) {
    double acc = 0;
    for (std::size_t q = b; q < e; ++q) acc += p[q];
    return acc;
  });
  return s * g.dx * g.dx * g.dx;
}

}  // namespace mb
