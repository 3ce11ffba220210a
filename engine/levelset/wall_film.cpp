#include "engine/levelset/wall_film.h"

#include "engine/levelset/geometry.h"

#include <algorithm>
#include <array>
#include <cmath>

namespace mb {

FilmFloor filmFloor(const Vec3d& gravity, const DomainBoundary& boundary) {
  FilmFloor f;
  int a = 0;
  for (int d = 1; d < 3; ++d)
    if (std::abs(gravity[d]) > std::abs(gravity[a])) a = d;
  if (gravity[a] == 0.0) return f;
  const bool low = gravity[a] < 0.0;
  if (boundary[std::size_t(2 * a + (low ? 0 : 1))] != BoundaryKind::Wall) return f;
  f.axis = a;
  f.low = low;
  return f;
}

namespace {

// The floor's two tangential axes and the first two layers along its axis.
struct FloorIndex {
  int a, t1, t2, n1, n2, l0, l1;
  FloorIndex(const GridShape& g, const FilmFloor& fl) {
    const int n[3] = {g.nx, g.ny, g.nz};
    a = fl.axis;
    t1 = (a + 1) % 3;
    t2 = (a + 2) % 3;
    n1 = n[t1];
    n2 = n[t2];
    l0 = fl.low ? 0 : n[a] - 1;
    l1 = fl.low ? 1 : n[a] - 2;
  }
  std::array<int, 3> cell(int p, int q, int layer) const {
    std::array<int, 3> c{};
    c[std::size_t(a)] = layer;
    c[std::size_t(t1)] = p;
    c[std::size_t(t2)] = q;
    return c;
  }
};


}  // namespace

void snapshotWallFilm(const GridShape& g, const FilmFloor& floor, const Array3f& phi, WallFilmWorkspace& ws) {
  if (floor.axis < 0) return;
  const FloorIndex fi(g, floor);
  if (fi.l1 < 0 || fi.l1 >= (floor.axis == 0 ? g.nx : floor.axis == 1 ? g.ny : g.nz)) {
    ws.before.clear();  // a floor one cell deep holds no film: transportWallFilm then does nothing
    return;
  }
  const std::size_t m = std::size_t(fi.n1) * fi.n2;
  ws.before.resize(2 * m);
  for (int q = 0; q < fi.n2; ++q)
    for (int p = 0; p < fi.n1; ++p) {
      const auto c0 = fi.cell(p, q, fi.l0), c1 = fi.cell(p, q, fi.l1);
      ws.before[std::size_t(p) + std::size_t(fi.n1) * q] = phi(c0[0], c0[1], c0[2]);
      ws.before[m + std::size_t(p) + std::size_t(fi.n1) * q] = phi(c1[0], c1[1], c1[2]);
    }
}

std::size_t transportWallFilm(const GridShape& g, const FilmFloor& floor, const DomainBoundary& boundary,
                              const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                              const Array3u8* kinds, Array3f& phi, WallFilmWorkspace& ws) {
  if (floor.axis < 0) return 0;
  const FloorIndex fi(g, floor);
  const std::size_t m = std::size_t(fi.n1) * fi.n2;
  if (ws.before.size() != 2 * m) return 0;  // no snapshot of this shape (a floor one cell deep)
  const double dx = g.dx, invDx = 1.0 / dx, half = 0.5 * dx;
  const Array3f* mac[3] = {&u, &v, &w};
  const bool hasKinds = kinds && kinds->size() == g.cellCount();
  auto solid = [&](const std::array<int, 3>& c) {
    return hasKinds && (*kinds)(c[0], c[1], c[2]) == std::uint8_t(CellKind::Solid);
  };
  ws.f.assign(m, 0.0);
  ws.film.assign(m, 0);
  std::size_t count = 0;
  for (int q = 0; q < fi.n2; ++q)
    for (int p = 0; p < fi.n1; ++p) {
      const std::size_t c = std::size_t(p) + std::size_t(fi.n1) * q;
      const auto c0 = fi.cell(p, q, fi.l0), c1 = fi.cell(p, q, fi.l1);
      ws.f[c] = solid(c0) ? 0.0 : cellFraction(ws.before[c], invDx);
      const bool film = !solid(c0) && ws.before[m + c] >= half && phi(c1[0], c1[1], c1[2]) >= half &&
                        ws.f[c] < 1.0;
      ws.film[c] = film ? 1 : 0;
      count += film;
    }
  if (count == 0) return 0;

  // The velocity normal to a tangential face, in the first row: axis t (t1 or t2), face index s along it
  // (between cells s - 1 and s), at (p, q) of the other axis.
  auto faceVelocity = [&](int t, const std::array<int, 3>& faceIdx) {
    return double((*mac[t])(faceIdx[0], faceIdx[1], faceIdx[2]));
  };
  // Substeps so that no film cell sends out more than it holds.
  double maxOut = 0.0;
  for (int q = 0; q < fi.n2; ++q)
    for (int p = 0; p < fi.n1; ++p) {
      const std::size_t c = std::size_t(p) + std::size_t(fi.n1) * q;
      if (!ws.film[c]) continue;
      double out = 0.0;
      for (int s = 0; s < 2; ++s) {
        const int t = s == 0 ? fi.t1 : fi.t2;
        const int idx = s == 0 ? p : q;
        const auto lo = fi.cell(p, q, fi.l0);
        auto hi = lo;
        hi[std::size_t(t)] = idx + 1;
        out += std::max(0.0, -faceVelocity(t, lo)) + std::max(0.0, faceVelocity(t, hi));
      }
      maxOut = std::max(maxOut, out);
    }
  // CFL 1/2 on each cell's outflow keeps the limited scheme's fractions non-negative.
  const int substeps = std::max(1, int(std::ceil(maxOut * dt * invDx / 0.5)));
  const double h = dt / substeps * invDx;
  ws.fNew = ws.f;
  for (int it = 0; it < substeps; ++it) {
    ws.fStart = ws.fNew;  // explicit: every flux of the substep reads the fractions at its start
    // Each face once: the face at the low side of cell (p, q) along t.
    for (int s = 0; s < 2; ++s) {
      const int t = s == 0 ? fi.t1 : fi.t2;
      const int nt = s == 0 ? fi.n1 : fi.n2;
      const BoundaryKind lowSide = boundary[std::size_t(2 * t)], highSide = boundary[std::size_t(2 * t + 1)];
      for (int q = 0; q < fi.n2; ++q)
        for (int p = 0; p < fi.n1; ++p) {
          const int idx = s == 0 ? p : q;
          for (int face = idx; face <= (idx == nt - 1 ? idx + 1 : idx); ++face) {
            // face between cell a (face - 1) and cell b (face) along t.
            const int ia = face - 1, ib = face;
            auto cellAt = [&](int along) {
              return s == 0 ? std::size_t(along) + std::size_t(fi.n1) * q : std::size_t(p) + std::size_t(fi.n1) * along;
            };
            const bool aIn = ia >= 0, bIn = ib < nt;
            const std::size_t ca = aIn ? cellAt(ia) : 0, cb = bIn ? cellAt(ib) : 0;
            const bool aFilm = aIn && ws.film[ca], bFilm = bIn && ws.film[cb];
            if (!aFilm && !bFilm) continue;
            auto fidx = fi.cell(p, q, fi.l0);
            fidx[std::size_t(t)] = face;
            const double vel = faceVelocity(t, fidx);
            if (vel == 0.0) continue;
            if (!aIn && lowSide != BoundaryKind::Open) continue;
            if (!bIn && highSide != BoundaryKind::Open) continue;
            if (aIn && !aFilm) {
              auto cc = fi.cell(p, q, fi.l0);
              cc[std::size_t(t)] = ia;
              if (solid(cc)) continue;
            }
            if (bIn && !bFilm) {
              auto cc = fi.cell(p, q, fi.l0);
              cc[std::size_t(t)] = ib;
              if (solid(cc)) continue;
            }
            // Upwind fraction: a film cell's current one, a thicker cell's before the advection; nothing
            // enters through an open side.
            auto valueAt = [&](int along, double& out) {  // false outside the domain or in a Solid cell
              if (along < 0 || along >= nt) return false;
              auto cc = fi.cell(p, q, fi.l0);
              cc[std::size_t(t)] = along;
              if (solid(cc)) return false;
              const std::size_t k = cellAt(along);
              out = ws.film[k] ? ws.fStart[k] : ws.f[k];
              return true;
            };
            const int iu = vel > 0.0 ? ia : ib, id = vel > 0.0 ? ib : ia, iuu = vel > 0.0 ? ia - 1 : ib + 1;
            double up = 0.0, down = 0.0, upup = 0.0;
            if (valueAt(iu, up)) {
              // Second-order upwind with the minmod limiter (TVD): the face value moves from the upwind
              // cell's toward the downwind one by half the limited slope, less the part the flux crosses.
              const bool hasDown = valueAt(id, down), hasUpUp = valueAt(iuu, upup);
              if (hasDown && hasUpUp) {
                const double s1 = up - upup, s2 = down - up;
                const double slope = s1 * s2 <= 0.0 ? 0.0 : (std::abs(s1) < std::abs(s2) ? s1 : s2);
                up += 0.5 * (1.0 - std::abs(vel) * h) * slope;
              }
            }
            const double flux = vel * h * up;  // from a to b, in cell fractions
            if (aFilm) ws.fNew[ca] -= flux;
            if (bFilm) ws.fNew[cb] += flux;
          }
        }
    }
    // The CFL bound keeps the fractions non-negative up to rounding.
    for (std::size_t c = 0; c < m; ++c)
      if (ws.film[c]) ws.fNew[c] = std::max(ws.fNew[c], 0.0);
  }
  // Whether the second row's cell at (p, q) has a liquid neighbour other than the film cell below it.
  const int nAxis = floor.axis == 0 ? g.nx : floor.axis == 1 ? g.ny : g.nz;
  auto bordersLiquid = [&](int p, int q) {
    auto liquid = [&](int pp, int qq, int layer) {
      if (pp < 0 || qq < 0 || pp >= fi.n1 || qq >= fi.n2 || layer < 0 || layer >= nAxis) return false;
      const auto c = fi.cell(pp, qq, layer);
      return phi(c[0], c[1], c[2]) < 0.0f;
    };
    const int l2 = fi.l1 + (fi.l1 - fi.l0);
    return liquid(p - 1, q, fi.l1) || liquid(p + 1, q, fi.l1) || liquid(p, q - 1, fi.l1) ||
           liquid(p, q + 1, fi.l1) || liquid(p, q, l2);
  };
  for (int q = 0; q < fi.n2; ++q)
    for (int p = 0; p < fi.n1; ++p) {
      const std::size_t c = std::size_t(p) + std::size_t(fi.n1) * q;
      if (!ws.film[c]) continue;
      const auto c0 = fi.cell(p, q, fi.l0), c1 = fi.cell(p, q, fi.l1);
      float& phi0 = phi(c0[0], c0[1], c0[2]);
      float& phi1 = phi(c1[0], c1[1], c1[2]);
      const double f = ws.fNew[c];
      if (f <= 0.0) {
        phi0 = std::max(phi0, float(half));
        continue;
      }
      phi0 = float((0.5 - std::min(f, 1.0)) * dx);
      // The cell above: the rest of a fraction above 1; else its distance to the film's surface, one cell
      // farther than the film cell's. The advection leaves there a blend of older distances, which the
      // reinitialization's wall-film rule (evolve.cpp) would read as the film's slope: nearer than 2 phi0,
      // the continuation no longer crosses the wall and the cell drifts toward a distance, losing its
      // fraction (a film of 0.6 dx in a stagnation flow: -9.0% in 1 s with the blend, -0.3% with this).
      // Where the cell above borders liquid of its own (a drop about to land), its value measures that
      // surface and only comes nearer.
      const double above = f > 1.0 ? (0.5 - std::min(f - 1.0, 1.0)) * dx : double(phi0) + dx;
      phi1 = bordersLiquid(p, q) ? std::min(phi1, float(above)) : float(above);
    }
  return count;
}

}  // namespace mb
