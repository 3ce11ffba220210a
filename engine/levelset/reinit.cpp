#include "engine/levelset/reinit.h"

#include <algorithm>
#include <cmath>

#include "engine/core/parallel.h"

namespace mb {

namespace {

constexpr double kInvSqrt3 = 0.57735026918962576;

}  // namespace

int reinitialize(const GridShape& g, Array3f& phi, int bandCells, ReinitWorkspace& ws, int maxRounds) {
  const int nx = phi.nx, ny = phi.ny, nz = phi.nz;
  if (nx == 0 || ny == 0 || nz == 0) return 0;
  if (ws.dist.nx != nx || ws.dist.ny != ny || ws.dist.nz != nz) ws.dist.resize(nx, ny, nz);
  if (ws.fixed.nx != nx || ws.fixed.ny != ny || ws.fixed.nz != nz) ws.fixed.resize(nx, ny, nz);
  const double h = g.dx;
  const double cap = std::max(bandCells, 1) * h;
  const float* p = phi.ptr();
  double* d = ws.dist.ptr();
  std::uint8_t* fx = ws.fixed.ptr();
  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * std::size_t(ny);
  // Per z-slab: x range, y range of its interface cells (empty: lo > hi).
  ws.slabBox.assign(4 * std::size_t(nz), 0);

  // 1. Interface cells: distance from the linear zero crossings per axis (parallel, independent cells).
  parallelBlocks(std::size_t(nz), 1, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k) {
      int* box = &ws.slabBox[4 * std::size_t(k)];
      box[0] = nx; box[1] = -1; box[2] = ny; box[3] = -1;
      for (int j = 0; j < ny; ++j) {
        std::size_t idx = phi.index(0, j, k);
        for (int i = 0; i < nx; ++i, ++idx) {
          const double c = p[idx];
          const bool pos = c >= 0;
          double inv2 = 0;  // sum of 1/theta^2
          bool iface = false;
          auto axis = [&](int a, int n, std::size_t s) {
            double theta = 2.0;  // in cells; > 1 means no crossing on this axis
            for (int sgn = -1; sgn <= 1; sgn += 2) {
              if ((sgn < 0 && a == 0) || (sgn > 0 && a == n - 1)) continue;
              const double nb = p[sgn < 0 ? idx - s : idx + s];
              if ((nb >= 0) != pos) theta = std::min(theta, c / (c - nb));
            }
            if (theta <= 1.0) {
              iface = true;
              if (theta <= 0.0) inv2 = INFINITY;  // phi == 0 exactly: on the interface
              else inv2 += 1.0 / (theta * theta);
            }
          };
          axis(i, nx, 1);
          axis(j, ny, sy);
          axis(k, nz, sz);
          fx[idx] = iface ? 1 : 0;
          if (!iface) { d[idx] = cap; continue; }
          box[0] = std::min(box[0], i); box[1] = std::max(box[1], i);
          box[2] = std::min(box[2], j); box[3] = std::max(box[3], j);
          // The per-axis estimate is exact for a plane only when it crosses all three axes within a cell,
          // and overestimates otherwise; |phi| / |grad phi| (central differences) is exact for any linear
          // phi and first-order insensitive to a smooth rescaling of phi. Take the smaller: the per-axis
          // value bounds the gradient estimate where phi has a kink (|grad phi| underestimated).
          double dist = h / std::sqrt(inv2);
          const double gn = levelSetGradient(phi, h, i, j, k).norm();
          if (gn > 0) dist = std::min(dist, std::abs(c) / gn);
          d[idx] = std::min(cap, dist);
        }
      }
    }
  });

  // The sweeps' box: the interface cells' bounding box grown by the reach of the cap.
  const int grow = int(std::ceil(std::sqrt(3.0) * std::max(bandCells, 1))) + 1;
  int lo[3] = {nx, ny, nz}, hi[3] = {-1, -1, -1};
  for (int k = 0; k < nz; ++k) {
    const int* box = &ws.slabBox[4 * std::size_t(k)];
    if (box[1] < box[0]) continue;
    lo[0] = std::min(lo[0], box[0]); hi[0] = std::max(hi[0], box[1]);
    lo[1] = std::min(lo[1], box[2]); hi[1] = std::max(hi[1], box[3]);
    lo[2] = std::min(lo[2], k); hi[2] = k;
  }
  const int n[3] = {nx, ny, nz};
  for (int a = 0; a < 3; ++a) { lo[a] = std::max(0, lo[a] - grow); hi[a] = std::min(n[a] - 1, hi[a] + grow); }

  // 2. Fast sweeping over the 8 orderings (serial Gauss-Seidel), repeated until a round changes nothing.
  int rounds = 0;
  for (; rounds < maxRounds && hi[0] >= lo[0];) {
    ++rounds;
    bool changed = false;
    for (int dir = 0; dir < 8; ++dir) {
      const int di = (dir & 1) ? -1 : 1, dj = (dir & 2) ? -1 : 1, dk = (dir & 4) ? -1 : 1;
      for (int kk = lo[2]; kk <= hi[2]; ++kk) {
        const int k = dk > 0 ? kk : lo[2] + hi[2] - kk;
        for (int jj = lo[1]; jj <= hi[1]; ++jj) {
          const int j = dj > 0 ? jj : lo[1] + hi[1] - jj;
          for (int ii = lo[0]; ii <= hi[0]; ++ii) {
            const int i = di > 0 ? ii : lo[0] + hi[0] - ii;
            const std::size_t idx = std::size_t(i) + sy * j + sz * k;
            if (fx[idx]) continue;
            const double a = std::min(i > 0 ? d[idx - 1] : cap, i < nx - 1 ? d[idx + 1] : cap);
            const double b = std::min(j > 0 ? d[idx - sy] : cap, j < ny - 1 ? d[idx + sy] : cap);
            const double c = std::min(k > 0 ? d[idx - sz] : cap, k < nz - 1 ? d[idx + sz] : cap);
            // The update is at least min + h/sqrt(3): skip cells it cannot improve (most of the band's far side).
            if (std::min({a, b, c}) + kInvSqrt3 * h >= d[idx]) continue;
            const double x = std::min(eikonalUpdate(a, b, c, h), cap);
            if (x < d[idx]) {
              // Only count changes that matter (1e-9 dx) so the loop terminates on round-off.
              if (d[idx] - x > 1e-9 * h) changed = true;
              d[idx] = x;
            }
          }
        }
      }
    }
    if (!changed) break;
  }

  // 3. Signed result, clamped to the band.
  float* q = phi.ptr();
  parallelBlocks(phi.size(), std::size_t(1) << 16, [&](std::size_t b, std::size_t e) {
    for (std::size_t idx = b; idx < e; ++idx) {
      const double dd = std::min(d[idx], cap);
      q[idx] = float(q[idx] >= 0 ? dd : -dd);
    }
  });
  return rounds;
}

}  // namespace mb
