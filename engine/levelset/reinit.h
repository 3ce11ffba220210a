#pragma once
/// \file
/// Reinitialization of a cell-centred level set to a signed distance function, keeping its zero
/// isocontour in place: the cells next to the interface get their sub-cell distance from the linear
/// zero crossings along each axis, then the eikonal equation |grad d| = 1 is solved outward from them by
/// fast sweeping (Zhao 2005, "A fast sweeping method for eikonal equations"), limited to a band.
/// Also small gradient/normal helpers shared by the fire model.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"

namespace mb {

/// Buffers of reinitialize(), allocated on first use and reused.
struct ReinitWorkspace {
  Array3d dist;    ///< unsigned distance being swept (double: the sweeps compare values for convergence)
  Array3u8 fixed;  ///< 1 for the interface cells, whose distance is kept
  std::vector<int> slabBox;  ///< per z-slab, the x and y range of its interface cells (the sweeps' box)
};

/// Godunov update of |grad d| = 1 with neighbour minima a, b, c per axis (Zhao 2005 eq. 2.4): the
/// largest root consistent with the upwind condition, adding axes one at a time. The sweeps of
/// reinitialize() and of the solids' material band use it.
inline double eikonalUpdate(double a, double b, double c, double h) {
  if (a > b) std::swap(a, b);
  if (b > c) std::swap(b, c);
  if (a > b) std::swap(a, b);
  double x = a + h;
  if (x <= b) return x;
  x = 0.5 * (a + b + std::sqrt(2.0 * h * h - (a - b) * (a - b)));
  if (x <= c) return x;
  const double s = a + b + c;
  const double disc = s * s - 3.0 * (a * a + b * b + c * c - h * h);
  return (s + std::sqrt(std::max(disc, 0.0))) / 3.0;
}

/// Reinitializes phi (cell-centred, world units, either sign convention) to signed distance.
/// Interface cells (a 6-neighbour of the opposite sign; phi >= 0 counts as positive) keep their sign and
/// take d = 1 / sqrt(sum over axes of 1/theta_a^2), theta_a = dx * phi/(phi - phi_nb) the distance to the
/// nearest linear zero crossing on axis a: exact for a plane, independent of |grad phi|, so the zero
/// isocontour does not move to first order. Other cells: first-order Godunov fast sweeping (8 orderings
/// per round, rounds repeated until nothing changes, at most maxRounds). Values beyond bandCells * dx are
/// clamped to +-bandCells * dx. The interface init is parallel; the sweeps are serial (Gauss-Seidel
/// order matters), about 8 * rounds visits of each cell in the box around the interface cells grown by
/// ceil(sqrt(3) bandCells) + 1 (a cell that many cells away cannot come under the cap: each update adds
/// at least dx / sqrt(3)), ~0.1 s per round at 128^3 on one core when the interface spans the grid; the
/// cells outside the box are the cap, and the result is the same as sweeping the whole grid. Deterministic.
/// Returns the number of sweep rounds done.
int reinitialize(const GridShape& g, Array3f& phi, int bandCells, ReinitWorkspace& ws, int maxRounds = 3);

/// grad phi at cell (i,j,k) by central differences (one-sided on the domain boundary, 0 on a 1-wide axis).
inline Vec3d levelSetGradient(const Array3f& phi, double dx, int i, int j, int k) {
  auto d = [&](int c, int n, int di, int dj, int dk) -> double {
    if (n <= 1) return 0.0;
    if (c == 0) return (double(phi(i + di, j + dj, k + dk)) - phi(i, j, k)) / dx;
    if (c == n - 1) return (double(phi(i, j, k)) - phi(i - di, j - dj, k - dk)) / dx;
    return (double(phi(i + di, j + dj, k + dk)) - phi(i - di, j - dj, k - dk)) / (2.0 * dx);
  };
  return Vec3d(d(i, phi.nx, 1, 0, 0), d(j, phi.ny, 0, 1, 0), d(k, phi.nz, 0, 0, 1));
}

/// Unit normal grad phi / |grad phi| at cell (i,j,k) (pointing toward phi > 0); zero where the gradient
/// vanishes.
inline Vec3d levelSetNormal(const Array3f& phi, double dx, int i, int j, int k) {
  const Vec3d gr = levelSetGradient(phi, dx, i, j, k);
  const double n = gr.norm();
  return n > 0 ? Vec3d(gr / n) : Vec3d::Zero();
}

}  // namespace mb
