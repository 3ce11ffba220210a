#include "engine/levelset/evolve.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <stdexcept>
#include <vector>

#include "engine/core/parallel.h"
#include "engine/levelset/hj_weno.h"

namespace mb {

namespace {

/// Cells per parallel block (rows are grouped to about this many): big enough to amortize the task,
/// small enough that a 64^3 grid still gives each core several blocks.
constexpr std::size_t kCellsPerBlock = 8192;
constexpr double kSqrt3 = 1.7320508075688772;

void ensureShape(Array3f& a, const Array3f& like) {
  if (!a.sameShape(like)) a.resize(like.nx, like.ny, like.nz);
}
void ensureShape(Array3u8& a, const Array3f& like) {
  if (a.nx != like.nx || a.ny != like.ny || a.nz != like.nz) a.resize(like.nx, like.ny, like.nz);
}

/// Offsets (in array elements) of samples c-3..c+3 along an axis of n samples and stride s, clamped to
/// [0, n-1]: the zero-gradient extension beyond the domain.
inline void axisOffsets(int c, int n, std::ptrdiff_t s, std::ptrdiff_t* o) {
  for (int t = -3; t <= 3; ++t) o[t + 3] = std::ptrdiff_t(std::clamp(c + t, 0, n - 1) - c) * s;
}

/// The seven samples phi_{c-3..c+3} along one axis, widened to double for the WENO weights.
inline void gather(const float* p, const std::ptrdiff_t* o, double* f) {
  for (int t = 0; t < 7; ++t) f[t] = double(p[o[t]]);
}

/// Godunov's |phi_a|^2 on one axis for phi_t + a |grad phi| = 0 from the one-sided derivatives dm = D^-,
/// dp = D^+ (Osher & Fedkiw eq. 6.3/6.4): for a > 0 the front moves outward, information comes from the
/// side where phi is smaller.
inline double godunovSquared(double dm, double dp, bool positiveSpeed) {
  if (positiveSpeed) {
    const double a = std::max(dm, 0.0), b = std::min(dp, 0.0);
    return std::max(a * a, b * b);
  }
  const double a = std::min(dm, 0.0), b = std::max(dp, 0.0);
  return std::max(a * a, b * b);
}

/// One Runge-Kutta stage: out = a base + (1 - a)(src + dt L(src)), L from rate(idx, fx, fy, fz) with the
/// seven-point stencils of src around cell idx per axis. out may be base (each cell reads base only at its
/// own index), never src. Parallel over blocks of x-rows; every cell is independent, so the result does
/// not depend on the thread count.
/// The cells [i0, i1) of x-row r (= j + ny k) of one Runge-Kutta stage: out = a base + (1 - a)(src + dt
/// L(src)), L from rate(idx, fx, fy, fz) with the seven-point stencils of src around cell idx per axis.
template <class Rate>
inline void rkRow(const float* ps, const float* pb, float* po, int nx, int ny, int nz, std::size_t r, int i0, int i1,
                  double a, double dt, const Rate& rate) {
  const std::ptrdiff_t sy = nx, sz = std::ptrdiff_t(nx) * ny;
  const double b = 1.0 - a;
  std::ptrdiff_t ox[7], oy[7], oz[7], oxInner[7];
  for (int t = 0; t < 7; ++t) oxInner[t] = t - 3;
  double fx[7], fy[7], fz[7];
  const int j = int(r % std::size_t(ny)), k = int(r / std::size_t(ny));
  axisOffsets(j, ny, sy, oy);
  axisOffsets(k, nz, sz, oz);
  const std::size_t row = std::size_t(nx) * r;
  for (int i = i0; i < i1; ++i) {
    const std::size_t idx = row + std::size_t(i);
    const float* p = ps + idx;
    const std::ptrdiff_t* oxi = oxInner;
    if (i < 3 || i >= nx - 3) { axisOffsets(i, nx, 1, ox); oxi = ox; }
    gather(p, oxi, fx);
    gather(p, oy, fy);
    gather(p, oz, fz);
    // A rate may replace the zero-gradient values beyond the domain (AirInflowAdvectionRate).
    if constexpr (requires { rate.fixGhosts(i, j, k, fx, fy, fz); })
      if (i < 3 || i >= nx - 3 || j < 3 || j >= ny - 3 || k < 3 || k >= nz - 3) rate.fixGhosts(i, j, k, fx, fy, fz);
    const double val = double(p[0]) + dt * rate(idx, fx, fy, fz);
    po[idx] = a == 0.0 ? float(val) : float(a * double(pb[idx]) + b * val);
  }
}

/// One Runge-Kutta stage over the whole grid (see rkRow). out may be base (each cell reads base only at
/// its own index), never src. Parallel over blocks of x-rows; every cell is independent, so the result
/// does not depend on the thread count.
template <class Rate>
void rkStage(const Array3f& src, const Array3f& base, double a, double dt, Array3f& out, const Rate& rate) {
  const int nx = src.nx, ny = src.ny, nz = src.nz;
  const std::size_t rows = std::size_t(ny) * std::size_t(nz);
  const std::size_t grain = std::max<std::size_t>(1, kCellsPerBlock / std::size_t(nx));
  const float* ps = src.ptr();
  const float* pb = base.ptr();
  float* po = out.ptr();
  parallelBlocks(rows, grain, [&](std::size_t r0, std::size_t r1) {
    for (std::size_t r = r0; r < r1; ++r) rkRow(ps, pb, po, nx, ny, nz, r, 0, nx, a, dt, rate);
  });
}

/// One Runge-Kutta stage over the band's runs only (ws.bandRuns: row, first cell, end cell).
template <class Rate>
void rkStageBand(const std::vector<std::uint32_t>& runs, const Array3f& src, const Array3f& base, double a, double dt,
                 Array3f& out, const Rate& rate) {
  const std::size_t n = runs.size() / 3;
  const float* ps = src.ptr();
  const float* pb = base.ptr();
  float* po = out.ptr();
  parallelBlocks(n, 64, [&](std::size_t q0, std::size_t q1) {
    for (std::size_t q = q0; q < q1; ++q)
      rkRow(ps, pb, po, src.nx, src.ny, src.nz, runs[3 * q], int(runs[3 * q + 1]), int(runs[3 * q + 2]), a, dt, rate);
  });
}

/// The cells a band-limited pass updates: those whose WENO5 stencils (3 cells along each axis) reach a
/// cell with |phi| < width, i.e. the band dilated by 3 cells (a box dilation, a superset of the axis
/// cross; a cell whose stencils see only clamped values would not change anyway); `dilation` narrows that
/// margin (PdeReinitOptions::bandDilation). Updating the band's
/// clamped neighbours lets the band follow the interface: a cell held at -width right behind a moving
/// front would otherwise never re-enter it. Stored as runs of x-rows (row, first cell, end cell), built
/// serially in row order.
void buildBandRuns(const Array3f& phi, float width, LevelSetWorkspace& ws, int dilation = 3) {
  const int nx = phi.nx, ny = phi.ny, nz = phi.nz;
  if (ws.bandMask.nx != nx || ws.bandMask.ny != ny || ws.bandMask.nz != nz) {
    ws.bandMask.resize(nx, ny, nz, 0);
    ws.bandMaskTmp.resize(nx, ny, nz, 0);
  }
  std::uint8_t* m = ws.bandMask.ptr();
  std::uint8_t* t = ws.bandMaskTmp.ptr();
  const float* p = phi.ptr();
  const std::size_t n = phi.size(), sy = std::size_t(nx), sz = std::size_t(nx) * ny;
  // Separable box dilation by 3 cells, one axis per pass, between the two byte masks.
  parallelBlocks(n, std::size_t(1) << 16, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) t[i] = std::abs(p[i]) < width ? 1 : 0;
  });
  auto dilate = [&](const std::uint8_t* src, std::uint8_t* dst, int axis, int axisLen, std::size_t stride) {
    parallelBlocks(std::size_t(nz), 1, [&](std::size_t k0, std::size_t k1) {
      for (int k = int(k0); k < int(k1); ++k)
        for (int j = 0; j < ny; ++j)
          for (int i = 0; i < nx; ++i) {
            const std::size_t idx = std::size_t(i) + sy * j + sz * k;
            const int c = axis == 0 ? i : (axis == 1 ? j : k);
            std::uint8_t v = 0;
            for (int d = std::max(0, c - dilation); d <= std::min(axisLen - 1, c + dilation); ++d)
              v |= src[idx + (std::ptrdiff_t(d) - c) * std::ptrdiff_t(stride)];
            dst[idx] = v;
          }
    });
  };
  dilate(t, m, 0, nx, 1);
  dilate(m, t, 1, ny, sy);
  dilate(t, m, 2, nz, sz);
  auto& runs = ws.bandRuns;
  runs.clear();
  const std::size_t rows = std::size_t(ny) * nz;
  for (std::size_t r = 0; r < rows; ++r) {
    const std::uint8_t* row = m + r * sy;
    int i = 0;
    while (i < nx) {
      while (i < nx && !row[i]) ++i;
      if (i == nx) break;
      const int start = i;
      while (i < nx && row[i]) ++i;
      runs.push_back(std::uint32_t(r));
      runs.push_back(std::uint32_t(start));
      runs.push_back(std::uint32_t(i));
    }
  }
}

/// TVD-RK3 over the band's runs: phi, stage1 and stage2 agree outside the band (the caller copies phi
/// into both stages first), so every stencil reads consistent values there.
template <class Rate>
void rk3StepBand(Array3f& phi, LevelSetWorkspace& ws, double dt, const Rate& rate) {
  rkStageBand(ws.bandRuns, phi, phi, 0.0, dt, ws.stage1, rate);
  rkStageBand(ws.bandRuns, ws.stage1, phi, 0.75, dt, ws.stage2, rate);
  rkStageBand(ws.bandRuns, ws.stage2, phi, 1.0 / 3.0, dt, phi, rate);
}

/// Shu-Osher TVD-RK3 over one step of length dt: phi <- RK3(phi) with the spatial operator `rate`.
template <class Rate>
void rk3Step(Array3f& phi, LevelSetWorkspace& ws, double dt, const Rate& rate) {
  ensureShape(ws.stage1, phi);
  ensureShape(ws.stage2, phi);
  rkStage(phi, phi, 0.0, dt, ws.stage1, rate);
  rkStage(ws.stage1, phi, 0.75, dt, ws.stage2, rate);
  rkStage(ws.stage2, phi, 1.0 / 3.0, dt, phi, rate);
}

/// max over cells of f(idx) (order-free, so any blocking gives the same value).
template <class F>
double maxOverCells(std::size_t n, const F& f) {
  return deterministicReduce<double>(
      n, std::size_t(1) << 15, 0.0,
      [&](std::size_t b, std::size_t e) {
        double m = 0;
        for (std::size_t i = b; i < e; ++i) m = std::max(m, f(i));
        return m;
      },
      [](double x, double y) { return std::max(x, y); });
}

int substepsFor(double dt, double maxRate, double cfl) {
  if (!(dt > 0) || !(maxRate > 0)) return dt > 0 ? 1 : 0;
  return std::max(1, int(std::ceil(dt * maxRate / std::max(cfl, 1e-6) - 1e-9)));
}

template <class SpeedAt>
int evolveNormal(const GridShape& g, double dt, Array3f& phi, LevelSetWorkspace& ws, double cfl, double maxSpeed,
                 const SpeedAt& speedAt) {
  if (phi.size() == 0) return 0;
  const int n = substepsFor(dt, kSqrt3 * maxSpeed / g.dx, cfl);
  if (n == 0) return 0;
  const double h = dt / n, invDx = 1.0 / g.dx;
  auto rate = [&](std::size_t idx, const double* fx, const double* fy, const double* fz) {
    const double V = speedAt(idx);
    if (V == 0.0) return 0.0;
    const bool pos = V > 0;
    const double s = godunovSquared(weno5Minus(fx), weno5Plus(fx), pos) +
                     godunovSquared(weno5Minus(fy), weno5Plus(fy), pos) +
                     godunovSquared(weno5Minus(fz), weno5Plus(fz), pos);
    return -V * std::sqrt(s) * invDx;
  };
  for (int s = 0; s < n; ++s) rk3Step(phi, ws, h, rate);
  return n;
}

}  // namespace

namespace {

/// Checks the face arrays, averages them to the cell centres (ws.uc, vc, wc) and returns the largest
/// (|u|+|v|+|w|)/dx over the cells, the CFL rate.
double prepareAdvection(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, const Array3f& phi,
                        LevelSetWorkspace& ws) {
  const int nx = phi.nx, ny = phi.ny, nz = phi.nz;
  if (u.nx != nx + 1 || u.ny != ny || u.nz != nz || v.nx != nx || v.ny != ny + 1 || v.nz != nz || w.nx != nx ||
      w.ny != ny || w.nz != nz + 1)
    throw std::invalid_argument("advectLevelSet: the MAC velocity does not match phi's shape");
  ensureShape(ws.uc, phi);
  ensureShape(ws.vc, phi);
  ensureShape(ws.wc, phi);
  // Face velocities to cell centres: the average of the two faces of each axis (exact for a velocity
  // linear in space, e.g. rigid rotation).
  float* pu = ws.uc.ptr();
  float* pv = ws.vc.ptr();
  float* pw = ws.wc.ptr();
  parallelBlocks(std::size_t(nz), 1, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < ny; ++j)
        for (int i = 0; i < nx; ++i) {
          const std::size_t idx = phi.index(i, j, k);
          pu[idx] = 0.5f * (u(i, j, k) + u(i + 1, j, k));
          pv[idx] = 0.5f * (v(i, j, k) + v(i, j + 1, k));
          pw[idx] = 0.5f * (w(i, j, k) + w(i, j, k + 1));
        }
  });
  const double invDx = 1.0 / g.dx;
  return maxOverCells(phi.size(), [&](std::size_t i) {
    return (std::abs(double(pu[i])) + std::abs(double(pv[i])) + std::abs(double(pw[i]))) * invDx;
  });
}

/// u . grad phi with each axis upwinded by the sign of its velocity component (Osher & Fedkiw 3.2).
struct AdvectionRate {
  const float *pu, *pv, *pw;
  double invDx;
  double operator()(std::size_t idx, const double* fx, const double* fy, const double* fz) const {
    const double a = pu[idx], b = pv[idx], c = pw[idx];
    double r = 0;
    if (a > 0) r += a * weno5Minus(fx); else if (a < 0) r += a * weno5Plus(fx);
    if (b > 0) r += b * weno5Minus(fy); else if (b < 0) r += b * weno5Plus(fy);
    if (c > 0) r += c * weno5Minus(fz); else if (c < 0) r += c * weno5Plus(fz);
    return -r * invDx;
  }
};

/// AdvectionRate with the open sides' ghost values of PhysBAM's BOUNDARY_PHI_WATER (the paper's library):
/// where the boundary cell is liquid (phi <= 0) and the boundary face carries flow into the domain faster
/// than the tolerance, the cells beyond it are air at their distance, m dx + max(-dx/2, phi_b) for the m-th;
/// elsewhere the zero-gradient values stay. Without it, air flowing in at an open side brought the liquid
/// of the boundary cell with it: a jet that had reached the open top of ball_pool.json left a one-cell
/// thread of liquid hanging from the top, falling at 5-9 m/s while the inflow rebuilt it, so the pool gained
/// liquid for the rest of the bake (+2.5% in 2 s).
struct AirInflowAdvectionRate : AdvectionRate {
  const Array3f *u, *v, *w;
  bool open[6];
  double tolerance, dx;
  void fixAxis(int c, int n, double inwardLow, double inwardHigh, bool openLow, bool openHigh, double* f) const {
    if (openLow && c < 3) {
      const double b = f[3 - c];
      if (b <= 0.0 && inwardLow > tolerance)
        for (int t = 0; t < 3 - c; ++t) f[t] = double(3 - c - t) * dx + std::max(-0.5 * dx, b);
    }
    if (openHigh && c >= n - 3) {
      const double b = f[3 + (n - 1 - c)];
      if (b <= 0.0 && inwardHigh > tolerance)
        for (int t = 3 + (n - c); t < 7; ++t) f[t] = double(c + t - 3 - (n - 1)) * dx + std::max(-0.5 * dx, b);
    }
  }
  void fixGhosts(int i, int j, int k, double* fx, double* fy, double* fz) const {
    const int nx = v->nx, ny = u->ny, nz = u->nz;
    fixAxis(i, nx, (*u)(0, j, k), -(*u)(nx, j, k), open[0], open[1], fx);
    fixAxis(j, ny, (*v)(i, 0, k), -(*v)(i, ny, k), open[2], open[3], fy);
    fixAxis(k, nz, (*w)(i, j, 0), -(*w)(i, j, nz), open[4], open[5], fz);
  }
};

}  // namespace

int advectLevelSet(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                   Array3f& phi, LevelSetWorkspace& ws, double cfl) {
  if (phi.size() == 0) return 0;
  const double maxRate = prepareAdvection(g, u, v, w, phi, ws);
  const int n = substepsFor(dt, maxRate, cfl);
  if (n == 0) return 0;
  const double h = dt / n;
  const AdvectionRate rate{ws.uc.ptr(), ws.vc.ptr(), ws.wc.ptr(), 1.0 / g.dx};
  for (int s = 0; s < n; ++s) rk3Step(phi, ws, h, rate);
  return n;
}

namespace {
template <class Rate>
int advectBand(const GridShape& g, double dt, double maxRate, Array3f& phi, LevelSetWorkspace& ws, double bandCells,
               double cfl, const Rate& rate) {
  const int n = substepsFor(dt, maxRate, cfl);
  if (n == 0) return 0;
  const double h = dt / n;
  const float width = float(bandCells * g.dx);
  // Substeps are grouped into chunks in which the fastest point moves at most a cell; each chunk
  // rebuilds the band around the moved interface, so it can never outrun the band (width >= 4 cells:
  // the interface stays at least 3 cells, WENO5's reach, inside it over a chunk).
  // A still or slow flow moves the interface less than a cell over the whole step: one chunk. (The old
  // int(floor(1 / max(cellsPerSubstep, 1e-12))) converted 1e12 to int, undefined behaviour that UBSan
  // reported for every still liquid; x86 gave INT_MIN, so it rebuilt the band every substep.)
  const double cellsPerSubstep = maxRate * h;
  const int perChunk = cellsPerSubstep * n <= 1.0 ? n : std::max(1, int(std::floor(1.0 / cellsPerSubstep)));
  ensureShape(ws.stage1, phi);
  ensureShape(ws.stage2, phi);
  float* p = phi.ptr();
  for (int s0 = 0; s0 < n; s0 += perChunk) {
    // Outside the band phi keeps its sign, clamped to the band's width; the stages agree with phi there.
    parallelBlocks(phi.size(), std::size_t(1) << 16, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) {
        if (!(std::abs(p[i]) < width)) p[i] = p[i] >= 0 ? width : -width;
        ws.stage1.data[i] = p[i];
        ws.stage2.data[i] = p[i];
      }
    });
    buildBandRuns(phi, width, ws);
    for (int s = s0; s < std::min(n, s0 + perChunk); ++s) rk3StepBand(phi, ws, h, rate);
  }
  return n;
}
}  // namespace

int advectLevelSetBand(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                       Array3f& phi, LevelSetWorkspace& ws, double bandCells, double cfl, const OpenSideInflow* inflow) {
  if (phi.size() == 0) return 0;
  const double maxRate = prepareAdvection(g, u, v, w, phi, ws);
  const AdvectionRate rate{ws.uc.ptr(), ws.vc.ptr(), ws.wc.ptr(), 1.0 / g.dx};
  bool anyOpen = false;
  if (inflow)
    for (BoundaryKind b : inflow->boundary) anyOpen = anyOpen || b == BoundaryKind::Open;
  if (!anyOpen) return advectBand(g, dt, maxRate, phi, ws, bandCells, cfl, rate);
  AirInflowAdvectionRate open{rate, &u, &v, &w, {}, inflow->tolerance, g.dx};
  for (int side = 0; side < 6; ++side) open.open[side] = inflow->boundary[std::size_t(side)] == BoundaryKind::Open;
  return advectBand(g, dt, maxRate, phi, ws, bandCells, cfl, open);
}

int evolveNormalSpeed(const GridShape& g, const Array3f& speed, double dt, Array3f& phi, LevelSetWorkspace& ws,
                      double cfl) {
  if (!speed.sameShape(phi)) throw std::invalid_argument("evolveNormalSpeed: speed and phi differ in shape");
  const float* sp = speed.ptr();
  const double maxSpeed = maxOverCells(speed.size(), [&](std::size_t i) { return std::abs(double(sp[i])); });
  return evolveNormal(g, dt, phi, ws, cfl, maxSpeed, [&](std::size_t idx) { return double(sp[idx]); });
}

int evolveNormalSpeed(const GridShape& g, float speed, double dt, Array3f& phi, LevelSetWorkspace& ws, double cfl) {
  const double V = speed;
  return evolveNormal(g, dt, phi, ws, cfl, std::abs(V), [&](std::size_t) { return V; });
}

int reinitializePde(const GridShape& g, Array3f& phi, LevelSetWorkspace& ws, const PdeReinitOptions& opt) {
  const int nx = phi.nx, ny = phi.ny, nz = phi.nz;
  if (phi.size() == 0) return 0;
  ensureShape(ws.phiInit, phi);
  ensureShape(ws.target, phi);
  ensureShape(ws.interfaceCell, phi);
  const double h = g.dx;
  const double band = std::max(opt.bandCells, 1) * h;
  std::copy(phi.data.begin(), phi.data.end(), ws.phiInit.data.begin());
  const float* p0 = ws.phiInit.ptr();
  float* tgt = ws.target.ptr();
  std::uint8_t* iface = ws.interfaceCell.ptr();
  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * std::size_t(ny);
  const bool linear = opt.linearGhosts;

  // Russo-Smereka: interface cells get D = dx phi0 / Dphi0 from phi0 alone (their eq. for D_ij, with the
  // max over the central and one-sided undivided differences so a kink of phi0 cannot inflate D).
  parallelBlocks(std::size_t(nz), 1, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < ny; ++j)
        for (int i = 0; i < nx; ++i) {
          const std::size_t idx = phi.index(i, j, k);
          const double c = p0[idx];
          const bool pos = c >= 0;
          bool cross = false;
          double central2 = 0, oneSided = 0, wallStep = 0;
          auto axis = [&](int a, int n, std::size_t s) {
            if (n <= 1) return;
            // Beyond the domain: the linear continuation (linearGhosts), or the cell's own value. The
            // continuation crosses zero inside the domain (between the wall and the cell centre) only where
            // it is larger than phi_0 in magnitude.
            const double lo = a > 0 ? double(p0[idx - s]) : linear ? 2 * c - double(p0[idx + s]) : c;
            const double hi = a < n - 1 ? double(p0[idx + s]) : linear ? 2 * c - double(p0[idx - s]) : c;
            if ((lo >= 0) != pos) {
              if (a > 0) cross = true;
              else if (linear && std::abs(lo) > std::abs(c)) wallStep = std::max(wallStep, std::abs(c - lo));
            }
            if ((hi >= 0) != pos) {
              if (a < n - 1) cross = true;
              else if (linear && std::abs(hi) > std::abs(c)) wallStep = std::max(wallStep, std::abs(hi - c));
            }
            // One-sided central difference on the boundary (the missing side mirrors the present one).
            const double cd = (a > 0 && a < n - 1) || linear ? 0.5 * (hi - lo) : (hi - lo);
            central2 += cd * cd;
            oneSided = std::max({oneSided, std::abs(hi - c), std::abs(c - lo)});
          };
          axis(i, nx, 1);
          axis(j, ny, sy);
          axis(k, nz, sz);
          iface[idx] = cross || wallStep > 0 ? 1 : 0;
          if (cross) {
            const double den = std::max({std::sqrt(central2), oneSided, 1e-30});
            tgt[idx] = float(h * c / den);
          } else if (wallStep > 0) {
            // The surface crosses only toward a wall (a film thinner than half a cell). Where the row above is
            // more than a cell farther from the surface (the advection stretched the film along the wall's
            // normal, as a film spreading over a floor thins) the continuation's zero, at h phi0 / |phi_1 -
            // phi0| from the centre, is the film's surface, and the cell takes that distance. Where it is
            // nearer (an exact distance never has it farther), that row measures another surface: a film's
            // edge, the jet above its foot; the continuation would thin the film by the ratio at every call,
            // so the cell keeps its value and its liquid fraction 1/2 - phi/dx. (Taking the continuation's
            // distance either way cost the liquid_stream test's level set 0.00924 of 0.01131 m^3 at 1 s, where
            // this keeps 0.01048; keeping every value let a stretched film thin twice as fast as it does.)
            tgt[idx] = float(c / std::max(1.0, wallStep / h));
          } else {
            tgt[idx] = 0.f;
          }
        }
  });

  const double dtau = std::max(opt.cfl, 1e-3) * h / kSqrt3;
  const int iters = opt.iterations > 0 ? opt.iterations : int(std::ceil(1.5 * band / dtau)) + 2;
  const double invDx = 1.0 / h;
  auto rate = [&](std::size_t idx, const double* fx, const double* fy, const double* fz) {
    const bool pos = p0[idx] >= 0;
    const double S = pos ? 1.0 : -1.0;
    if (iface[idx]) return -(S * std::abs(fx[3]) - double(tgt[idx])) * invDx;
    const double s = godunovSquared(weno5Minus(fx), weno5Plus(fx), pos) +
                     godunovSquared(weno5Minus(fy), weno5Plus(fy), pos) +
                     godunovSquared(weno5Minus(fz), weno5Plus(fz), pos);
    return -S * (std::sqrt(s) * invDx - 1.0);
  };
  if (opt.narrowBand) {
    // Only cells with |phi0| < band iterate; the rest take +-band now (the final clamp would give them
    // that anyway) so the stencils of the band's edge read the clamped values in every stage.
    const float fb = float(band);
    float* q = phi.ptr();
    ensureShape(ws.stage1, phi);
    ensureShape(ws.stage2, phi);
    parallelBlocks(phi.size(), std::size_t(1) << 16, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) {
        if (!(std::abs(p0[i]) < fb)) q[i] = p0[i] >= 0 ? fb : -fb;
        ws.stage1.data[i] = q[i];
        ws.stage2.data[i] = q[i];
      }
    });
    buildBandRuns(ws.phiInit, fb, ws, opt.bandDilation);
    for (int it = 0; it < iters; ++it) rk3StepBand(phi, ws, dtau, rate);
  } else {
    for (int it = 0; it < iters; ++it) rk3Step(phi, ws, dtau, rate);
  }

  // Clamp to the band; the sign stays that of phi0 (a far cell the front has not reached keeps its side).
  float* q = phi.ptr();
  const float fb = float(band);
  parallelBlocks(phi.size(), std::size_t(1) << 16, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {
      const float mag = std::min(std::abs(q[i]), fb);
      q[i] = p0[i] >= 0 ? mag : -mag;
    }
  });
  return iters;
}

}  // namespace mb
