#include "engine/levelset/geometry.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "engine/core/parallel.h"
#include "engine/levelset/reinit.h"

namespace mb {

namespace {

/// The samples used for derivatives at index c on an axis of n cells: the 3-point window lo..lo+2 centred
/// on c in the interior and shifted inward on the boundary (second-order one-sided first derivatives),
/// with the first-derivative weights (times dx) at c. Two cells: first differences, no second derivative.
struct Window {
  int lo = 0, count = 0;        // count 0: the axis is 1 wide and contributes nothing
  double w1[3] = {0, 0, 0};     // d/dx at c = sum w1[s] phi(lo + s) / dx
  bool second = false;          // d2/dx2 = (phi(lo) - 2 phi(lo+1) + phi(lo+2)) / dx^2
};

inline Window window(int c, int n) {
  Window w;
  if (n <= 1) return w;
  if (n == 2) {
    w.lo = 0; w.count = 2; w.w1[0] = -1; w.w1[1] = 1;
    return w;
  }
  w.lo = std::clamp(c - 1, 0, n - 3);
  w.count = 3;
  w.second = true;
  const int off = c - w.lo;
  static constexpr double kW[3][3] = {{-1.5, 2.0, -0.5}, {-0.5, 0.0, 0.5}, {0.5, -2.0, 1.5}};
  for (int s = 0; s < 3; ++s) w.w1[s] = kW[off][s];
  return w;
}

}  // namespace

double levelSetCurvature(const Array3f& phi, double dx, int i, int j, int k) {
  const int c[3] = {i, j, k};
  const Window W[3] = {window(i, phi.nx), window(j, phi.ny), window(k, phi.nz)};
  // phi with axis a at window sample sa and axis b (if >= 0) at window sample sb, the rest at the cell.
  auto at = [&](int a, int sa, int b, int sb) -> double {
    int q[3] = {c[0], c[1], c[2]};
    q[a] = W[a].lo + sa;
    if (b >= 0) q[b] = W[b].lo + sb;
    return phi(q[0], q[1], q[2]);
  };
  double g[3] = {0, 0, 0}, H[3][3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
  for (int a = 0; a < 3; ++a) {
    for (int s = 0; s < W[a].count; ++s) g[a] += W[a].w1[s] * at(a, s, -1, 0);
    g[a] /= dx;
    if (W[a].second) H[a][a] = (at(a, 0, -1, 0) - 2.0 * at(a, 1, -1, 0) + at(a, 2, -1, 0)) / (dx * dx);
  }
  for (int a = 0; a < 3; ++a)
    for (int b = a + 1; b < 3; ++b) {
      double s = 0;  // tensor product of the two first-derivative stencils
      for (int p = 0; p < W[a].count; ++p)
        for (int r = 0; r < W[b].count; ++r)
          if (W[a].w1[p] != 0 && W[b].w1[r] != 0) s += W[a].w1[p] * W[b].w1[r] * at(a, p, b, r);
      H[a][b] = H[b][a] = s / (dx * dx);
    }
  const double gx = g[0], gy = g[1], gz = g[2];
  const double g2 = gx * gx + gy * gy + gz * gz;
  if (!(g2 > 0)) return 0.0;
  const double num = gx * gx * (H[1][1] + H[2][2]) + gy * gy * (H[0][0] + H[2][2]) + gz * gz * (H[0][0] + H[1][1]) -
                     2.0 * (gx * gy * H[0][1] + gx * gz * H[0][2] + gy * gz * H[1][2]);
  return num / (g2 * std::sqrt(g2));
}

void computeNormals(const Array3f& phi, double dx, Array3f& nx, Array3f& ny, Array3f& nz) {
  for (Array3f* a : {&nx, &ny, &nz})
    if (!a->sameShape(phi)) a->resize(phi.nx, phi.ny, phi.nz);
  parallelBlocks(std::size_t(phi.nz), 1, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < phi.ny; ++j)
        for (int i = 0; i < phi.nx; ++i) {
          const Vec3d n = levelSetNormal(phi, dx, i, j, k);
          const std::size_t idx = phi.index(i, j, k);
          nx.data[idx] = float(n.x());
          ny.data[idx] = float(n.y());
          nz.data[idx] = float(n.z());
        }
  });
}

void computeCurvature(const Array3f& phi, double dx, Array3f& kappa, double maxCurvature) {
  if (!kappa.sameShape(phi)) kappa.resize(phi.nx, phi.ny, phi.nz);
  const double cap = maxCurvature > 0 ? maxCurvature : 1.0 / dx;
  parallelBlocks(std::size_t(phi.nz), 1, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < phi.ny; ++j)
        for (int i = 0; i < phi.nx; ++i)
          kappa(i, j, k) = float(std::clamp(levelSetCurvature(phi, dx, i, j, k), -cap, cap));
  });
}

namespace {

/// dx^3 times the sum of fraction(phi) over the cells whose kind is not `excluded` (kinds of another shape
/// exclude nothing), in fixed blocks so the sum is deterministic.
template <class Fraction>
double cellVolumeSum(const GridShape& g, const Array3f& phi, const Array3u8& kinds, std::uint8_t excluded,
                     const Fraction& fraction) {
  const float* p = phi.ptr();
  const std::uint8_t* kind = kinds.size() == phi.size() ? kinds.ptr() : nullptr;
  const double s = deterministicSum(phi.size(), std::size_t(1) << 15, [&](std::size_t b, std::size_t e) {
    double acc = 0;
    for (std::size_t q = b; q < e; ++q)
      if (!(kind && kind[q] == excluded)) acc += fraction(double(p[q]));
    return acc;
  });
  return s * g.dx * g.dx * g.dx;
}

}  // namespace

double levelSetVolume(const GridShape& g, const Array3f& phi, const Array3u8& kinds, std::uint8_t excluded) {
  const double eps = 1.5 * g.dx;
  return cellVolumeSum(g, phi, kinds, excluded, [eps](double phiC) {
    const double x = -phiC;
    return x <= -eps ? 0.0 : x >= eps ? 1.0 : 0.5 + x / (2.0 * eps) + std::sin(std::numbers::pi * x / eps) / (2.0 * std::numbers::pi);
  });
}

double levelSetVolume(const GridShape& g, const Array3f& phi) { return levelSetVolume(g, phi, Array3u8{}, 0); }

double cellFractionVolume(const GridShape& g, const Array3f& phi, const Array3u8& kinds, std::uint8_t excluded) {
  const double inv = 1.0 / g.dx;
  return cellVolumeSum(g, phi, kinds, excluded, [inv](double phiC) { return cellFraction(phiC, inv); });
}

}  // namespace mb
