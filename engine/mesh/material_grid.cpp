#include "engine/mesh/material_grid.h"

#include <algorithm>
#include <atomic>
#include <cmath>

#include <Eigen/Dense>

#include "engine/core/parallel.h"
#include "engine/levelset/reinit.h"
#include "engine/levelset/hj_weno.h"

namespace mb {

namespace {

constexpr int kT = MaterialGrid::kTileSize;
constexpr int kP = MaterialGrid::kTilePoints;
constexpr double kSqrt3 = 1.7320508075688772;
constexpr double kInvSqrt3 = 0.57735026918962576;
/// Padded tile for the WENO5 stencils: 3 points on each side.
constexpr int kPad = 3;
constexpr int kPadN = kT + 2 * kPad;

inline float signedBackground(const MaterialGrid& g, std::size_t tile) {
  return g.tileSign[tile] < 0 ? -g.background : g.background;
}

/// Lattice origin of the tile at `slot` s.
inline Vec3i tileOrigin(const MaterialGrid& g, std::size_t s) { return g.tileCoord(s) * kT; }

/// Value of lattice point l (inside the box) in `src`, an array laid out like g.values.
inline float valueIn(const MaterialGrid& g, const float* src, const Vec3i& l) {
  const std::size_t t = std::size_t(g.tileIndex(l.x() >> 3, l.y() >> 3, l.z() >> 3));
  const int s = g.slot[t];
  if (s < 0) return signedBackground(g, t);
  return src[std::size_t(s) * kP + MaterialGrid::localIndex(l.x(), l.y(), l.z())];
}

/// Godunov's |phi_a|^2 on one axis for phi_t + V |grad phi| = 0 with V < 0 (the front moves toward
/// phi < 0): Osher & Fedkiw eq. 6.3-6.4, information comes from the side where phi is larger.
inline double godunovInward(double dm, double dp) {
  const double a = std::min(dm, 0.0), b = std::max(dp, 0.0);
  return std::max(a * a, b * b);
}

/// One TVD-RK3 stage over the band: out = a base + (1 - a)(src + h S |grad src|), WENO5 stencils from a
/// padded copy of each tile (neighbouring tiles' values or their background, clamped to the box). Each
/// point reads base only at its own index, so out may be base, never src.
void rkStage(const MaterialGrid& g, const float* src, const float* base, const float* speed, double a, double h,
             double invDx, float* out) {
  const float bg = g.background;
  parallelBlocks(g.tileCount(), 1, [&](std::size_t s0, std::size_t s1) {
    float pad[kPadN * kPadN * kPadN];
    for (std::size_t s = s0; s < s1; ++s) {
      const Vec3i o = tileOrigin(g, s);
      for (int c = 0; c < kPadN; ++c)
        for (int b = 0; b < kPadN; ++b)
          for (int q = 0; q < kPadN; ++q) {
            const Vec3i l(std::clamp(o.x() + q - kPad, 0, g.dims.x() - 1), std::clamp(o.y() + b - kPad, 0, g.dims.y() - 1),
                          std::clamp(o.z() + c - kPad, 0, g.dims.z() - 1));
            pad[q + kPadN * (b + kPadN * c)] = valueIn(g, src, l);
          }
      const std::size_t base0 = s * kP;
      for (int k = 0; k < kT; ++k)
        for (int j = 0; j < kT; ++j)
          for (int i = 0; i < kT; ++i) {
            const std::size_t idx = base0 + std::size_t(MaterialGrid::localIndex(i, j, k));
            if (!g.inBox(o + Vec3i(i, j, k))) { out[idx] = src[idx]; continue; }
            const int p = (i + kPad) + kPadN * ((j + kPad) + kPadN * (k + kPad));
            double val = double(src[idx]);
            const double S = speed[idx];
            if (S != 0.0) {
              double fx[7], fy[7], fz[7];
              for (int t = 0; t < 7; ++t) {
                fx[t] = pad[p + (t - 3)];
                fy[t] = pad[p + (t - 3) * kPadN];
                fz[t] = pad[p + (t - 3) * kPadN * kPadN];
              }
              const double sq = godunovInward(weno5Minus(fx), weno5Plus(fx)) +
                                godunovInward(weno5Minus(fy), weno5Plus(fy)) +
                                godunovInward(weno5Minus(fz), weno5Plus(fz));
              val += h * S * std::sqrt(sq) * invDx;
            }
            const double r = a == 0.0 ? val : a * double(base[idx]) + (1.0 - a) * val;
            out[idx] = std::clamp(float(r), -bg, bg);
          }
    }
  });
}

/// Resets the index entries of `oldKeys` and sets those of g.tileKeys: O(tiles), not O(tile grid).
void reindex(MaterialGrid& g, const std::vector<std::int64_t>& oldKeys) {
  for (std::int64_t t : oldKeys) g.slot[std::size_t(t)] = -1;
  for (std::size_t s = 0; s < g.tileKeys.size(); ++s) g.slot[std::size_t(g.tileKeys[s])] = int(s);
}

/// Sign (+1 for phi >= 0) of the first in-box point of the tile at slot s.
std::int8_t tileValueSign(const MaterialGrid& g, std::size_t s) {
  const Vec3i o = tileOrigin(g, s);
  for (int k = 0; k < kT; ++k)
    for (int j = 0; j < kT; ++j)
      for (int i = 0; i < kT; ++i)
        if (g.inBox(o + Vec3i(i, j, k))) return g.values[s * kP + MaterialGrid::localIndex(i, j, k)] < 0 ? -1 : 1;
  return 1;
}

/// Drops the tiles whose in-box points all have |phi| >= background (their sign goes to tileSign).
void pruneBand(MaterialGrid& g, MaterialGridWorkspace& ws) {
  const std::size_t nt = g.tileCount();
  std::vector<std::uint8_t>& keep = ws.nextKnown;  // scratch, one flag per tile
  keep.assign(nt, 0);
  parallelBlocks(nt, 16, [&](std::size_t s0, std::size_t s1) {
    for (std::size_t s = s0; s < s1; ++s) {
      const Vec3i o = tileOrigin(g, s);
      for (int k = 0; k < kT && !keep[s]; ++k)
        for (int j = 0; j < kT; ++j)
          for (int i = 0; i < kT; ++i)
            if (g.inBox(o + Vec3i(i, j, k)) && std::abs(g.values[s * kP + MaterialGrid::localIndex(i, j, k)]) < g.background)
              keep[s] = 1;
    }
  });
  ws.keys.clear();
  std::size_t w = 0;
  for (std::size_t s = 0; s < nt; ++s) {
    if (!keep[s]) {
      g.tileSign[std::size_t(g.tileKeys[s])] = tileValueSign(g, s);
      continue;
    }
    if (w != s) std::copy_n(g.values.begin() + std::ptrdiff_t(s * kP), kP, g.values.begin() + std::ptrdiff_t(w * kP));
    ws.keys.push_back(g.tileKeys[s]);
    ++w;
  }
  if (w == nt) return;
  g.values.resize(w * kP);
  g.tileKeys.swap(ws.keys);  // ws.keys now holds the old keys
  reindex(g, ws.keys);
}

/// Replaces the band by the tiles within `radius` tiles (Chebyshev) of a tile where phi changes sign
/// between 6-neighbours; kept tiles keep their values, new ones start at their sign times background.
void rebandAroundInterface(MaterialGrid& g, int radius, MaterialGridWorkspace& ws) {
  const std::size_t nt = g.tileCount();
  std::vector<std::uint8_t>& iface = ws.nextKnown;
  iface.assign(nt, 0);
  parallelBlocks(nt, 16, [&](std::size_t s0, std::size_t s1) {
    for (std::size_t s = s0; s < s1; ++s) {
      const Vec3i o = tileOrigin(g, s);
      for (int k = 0; k < kT && !iface[s]; ++k)
        for (int j = 0; j < kT && !iface[s]; ++j)
          for (int i = 0; i < kT; ++i) {
            const Vec3i l = o + Vec3i(i, j, k);
            if (!g.inBox(l)) continue;
            const bool neg = g.values[s * kP + MaterialGrid::localIndex(i, j, k)] < 0;
            bool change = false;
            for (int a = 0; a < 3 && !change; ++a) {
              Vec3i n = l;
              n[a] += 1;
              if (n[a] < g.dims[a]) change = (g.at(n) < 0) != neg;
            }
            if (change) { iface[s] = 1; break; }
          }
    }
  });
  std::vector<std::int64_t>& keys = ws.keys;
  keys.clear();
  for (std::size_t s = 0; s < nt; ++s) {
    if (!iface[s]) continue;
    const Vec3i t = g.tileCoord(s);
    const Vec3i lo = (t - Vec3i::Constant(radius)).cwiseMax(Vec3i::Zero());
    const Vec3i hi = (t + Vec3i::Constant(radius)).cwiseMin(g.tiles - Vec3i::Ones());
    for (int z = lo.z(); z <= hi.z(); ++z)
      for (int y = lo.y(); y <= hi.y(); ++y)
        for (int x = lo.x(); x <= hi.x(); ++x) keys.push_back(g.tileIndex(x, y, z));
  }
  std::sort(keys.begin(), keys.end());
  keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
  // Tiles leaving the band record their sign.
  for (std::size_t s = 0; s < nt; ++s)
    if (!std::binary_search(keys.begin(), keys.end(), g.tileKeys[s])) g.tileSign[std::size_t(g.tileKeys[s])] = tileValueSign(g, s);
  ws.values.resize(keys.size() * kP);
  parallelBlocks(keys.size(), 16, [&](std::size_t a, std::size_t b) {
    for (std::size_t n = a; n < b; ++n) {
      const std::size_t t = std::size_t(keys[n]);
      const int s = g.slot[t];
      float* dst = ws.values.data() + n * kP;
      if (s >= 0) std::copy_n(g.values.data() + std::size_t(s) * kP, kP, dst);
      else std::fill_n(dst, kP, signedBackground(g, t));
    }
  });
  g.tileKeys.swap(keys);  // ws.keys now holds the old keys
  g.values.swap(ws.values);
  reindex(g, ws.keys);
}

}  // namespace

void MaterialGrid::rebuildIndex() {
  slot.assign(tileGridSize(), -1);
  for (std::size_t s = 0; s < tileKeys.size(); ++s) slot[std::size_t(tileKeys[s])] = int(s);
}

std::size_t MaterialGrid::bytes() const {
  return tileKeys.capacity() * sizeof(std::int64_t) + values.capacity() * sizeof(float) +
         tileSign.capacity() * sizeof(std::int8_t) + slot.capacity() * sizeof(int);
}

void buildMaterialGrid(const Vec3i& dims, double dx, float background, const LatticeDistance& dist, MaterialGrid& g) {
  g.dims = dims;
  g.tiles = (dims + Vec3i::Constant(kT - 1)) / kT;
  g.background = background;
  const std::size_t ntg = g.tileGridSize();
  g.tileSign.assign(ntg, 1);
  // 1. One value per tile, at the lattice point (4,4,4) of the tile: every point of the tile is within
  //    4 sqrt(3) dx of it, so a 1-Lipschitz distance beyond background + that bound there rules the tile out.
  std::vector<std::uint8_t> candidate(ntg, 0);
  const double reach = background + 4.0 * kSqrt3 * dx;
  parallelBlocks(ntg, 256, [&](std::size_t a, std::size_t b) {
    for (std::size_t t = a; t < b; ++t) {
      const Vec3i tc(int(t % g.tiles.x()), int((t / g.tiles.x()) % g.tiles.y()), int(t / (std::size_t(g.tiles.x()) * g.tiles.y())));
      const double d = dist(tc * kT + Vec3i::Constant(kT / 2));
      g.tileSign[t] = d < 0 ? -1 : 1;
      candidate[t] = std::abs(d) < reach ? 1 : 0;
    }
  });
  std::vector<std::int64_t> cand;
  for (std::size_t t = 0; t < ntg; ++t)
    if (candidate[t]) cand.push_back(std::int64_t(t));
  // 2. Every point of the candidate tiles; keep those with a point inside the band.
  std::vector<float> vals(cand.size() * kP);
  std::vector<std::uint8_t> keep(cand.size(), 0);
  parallelBlocks(cand.size(), 4, [&](std::size_t a, std::size_t b) {
    for (std::size_t n = a; n < b; ++n) {
      const std::size_t t = std::size_t(cand[n]);
      const Vec3i o = Vec3i(int(t % g.tiles.x()), int((t / g.tiles.x()) % g.tiles.y()),
                            int(t / (std::size_t(g.tiles.x()) * g.tiles.y()))) * kT;
      for (int k = 0; k < kT; ++k)
        for (int j = 0; j < kT; ++j)
          for (int i = 0; i < kT; ++i) {
            const Vec3i l = o + Vec3i(i, j, k);
            float& v = vals[n * kP + MaterialGrid::localIndex(i, j, k)];
            if (!g.inBox(l)) { v = signedBackground(g, t); continue; }
            v = std::clamp(float(dist(l)), -background, background);
            if (std::abs(v) < background) keep[n] = 1;
          }
    }
  });
  g.tileKeys.clear();
  g.values.clear();
  for (std::size_t n = 0; n < cand.size(); ++n) {
    if (!keep[n]) continue;
    g.tileKeys.push_back(cand[n]);
    g.values.insert(g.values.end(), vals.begin() + std::ptrdiff_t(n * kP), vals.begin() + std::ptrdiff_t((n + 1) * kP));
  }
  g.rebuildIndex();
}

void shiftBand(MaterialGrid& g, float add) {
  const float bg = g.background;
  parallelBlocks(g.values.size(), std::size_t(1) << 15, [&](std::size_t a, std::size_t b) {
    for (std::size_t i = a; i < b; ++i) g.values[i] = std::clamp(g.values[i] + add, -bg, bg);
  });
}

int evolveBandNormalSpeed(MaterialGrid& g, const std::vector<float>& speed, double dx, double dt,
                          MaterialGridWorkspace& ws, double cfl) {
  const std::size_t n = g.values.size();
  if (n == 0 || !(dt > 0)) return 0;
  double maxS = 0;
  for (float s : speed) maxS = std::max(maxS, double(s));  // order-free
  if (!(maxS > 0)) return 0;
  const int steps = std::max(1, int(std::ceil(dt * kSqrt3 * maxS / dx / std::max(cfl, 1e-6) - 1e-9)));
  const double h = dt / steps, invDx = 1.0 / dx;
  ws.stage1.resize(n);
  ws.stage2.resize(n);
  float* phi = g.values.data();
  for (int s = 0; s < steps; ++s) {
    // Shu-Osher TVD-RK3 (Osher & Fedkiw section 3.5).
    rkStage(g, phi, phi, speed.data(), 0.0, h, invDx, ws.stage1.data());
    rkStage(g, ws.stage1.data(), phi, speed.data(), 0.75, h, invDx, ws.stage2.data());
    rkStage(g, ws.stage2.data(), phi, speed.data(), 1.0 / 3.0, h, invDx, phi);
  }
  return steps;
}

int reinitializeBand(MaterialGrid& g, double dx, MaterialGridWorkspace& ws, float keepBelow, int maxRounds) {
  const double cap = g.background;
  // 1. Move the band with the interface: points within `cap` of a sign change lie within this many tiles.
  const int radius = int(std::ceil((cap / dx + 1.0) / kT));
  rebandAroundInterface(g, radius, ws);
  const std::size_t nt = g.tileCount(), n = g.values.size();
  if (n == 0) return 0;
  ws.dist.resize(n);
  ws.fixed.resize(n);
  double* d = ws.dist.data();
  std::uint8_t* fx = ws.fixed.data();
  const float* p = g.values.data();
  const double h = dx;

  // 2. Known distances (parallel, independent points). Points outside the box are fixed at cap and
  //    never read (neighbour reads stop at the box).
  parallelBlocks(nt, 4, [&](std::size_t s0, std::size_t s1) {
    for (std::size_t s = s0; s < s1; ++s) {
      const Vec3i o = tileOrigin(g, s);
      for (int k = 0; k < kT; ++k)
        for (int j = 0; j < kT; ++j)
          for (int i = 0; i < kT; ++i) {
            const std::size_t idx = s * kP + std::size_t(MaterialGrid::localIndex(i, j, k));
            const Vec3i l = o + Vec3i(i, j, k);
            if (!g.inBox(l)) { fx[idx] = 1; d[idx] = cap; continue; }
            const double c = p[idx];
            if (keepBelow > 0) {
              fx[idx] = std::abs(c) < keepBelow ? 1 : 0;
              d[idx] = fx[idx] ? std::abs(c) : cap;
              continue;
            }
            // Sub-cell distance of the points next to the interface (reinit.cpp step 1).
            const bool pos = c >= 0;
            double inv2 = 0;
            bool iface = false;
            Vec3d grad;
            for (int a = 0; a < 3; ++a) {
              double theta = 2.0;
              double nb[2];
              bool has[2];
              for (int t = 0; t < 2; ++t) {
                Vec3i q = l;
                q[a] += t == 0 ? -1 : 1;
                has[t] = q[a] >= 0 && q[a] < g.dims[a];
                nb[t] = has[t] ? double(g.at(q)) : c;
                if (has[t] && (nb[t] >= 0) != pos) theta = std::min(theta, c / (c - nb[t]));
              }
              if (theta <= 1.0) {
                iface = true;
                if (theta <= 0.0) inv2 = INFINITY;
                else inv2 += 1.0 / (theta * theta);
              }
              if (g.dims[a] <= 1) grad[a] = 0;
              else if (!has[0]) grad[a] = (nb[1] - c) / h;
              else if (!has[1]) grad[a] = (c - nb[0]) / h;
              else grad[a] = (nb[1] - nb[0]) / (2 * h);
            }
            fx[idx] = iface ? 1 : 0;
            if (!iface) { d[idx] = cap; continue; }
            double dd = h / std::sqrt(inv2);
            const double gn = grad.norm();
            if (gn > 0) dd = std::min(dd, std::abs(c) / gn);
            d[idx] = std::min(cap, dd);
          }
    }
  });

  // 3. Fast sweeping (serial Gauss-Seidel). For each of the 8 orderings the tiles are visited in that
  //    direction's lexicographic order and the points of a tile likewise, so each point's upwind
  //    neighbours are updated before it: the same updates as a sweep of the dense box.
  auto distAt = [&](const Vec3i& l) -> double {
    for (int a = 0; a < 3; ++a)
      if (l[a] < 0 || l[a] >= g.dims[a]) return cap;
    const std::ptrdiff_t i = g.find(l);
    return i < 0 ? cap : d[i];
  };
  std::vector<int>& order = ws.order;
  int rounds = 0;
  for (; rounds < maxRounds;) {
    ++rounds;
    bool changed = false;
    for (int dir = 0; dir < 8; ++dir) {
      const int di = (dir & 1) ? -1 : 1, dj = (dir & 2) ? -1 : 1, dk = (dir & 4) ? -1 : 1;
      order.resize(nt);
      for (std::size_t s = 0; s < nt; ++s) order[s] = int(s);
      std::sort(order.begin(), order.end(), [&](int x, int y) {
        const Vec3i a = g.tileCoord(std::size_t(x)), b = g.tileCoord(std::size_t(y));
        if (a.z() != b.z()) return dk * a.z() < dk * b.z();
        if (a.y() != b.y()) return dj * a.y() < dj * b.y();
        return di * a.x() < di * b.x();
      });
      for (int s : order) {
        const Vec3i o = tileOrigin(g, std::size_t(s));
        const std::size_t base = std::size_t(s) * kP;
        for (int kk = 0; kk < kT; ++kk) {
          const int k = dk > 0 ? kk : kT - 1 - kk;
          for (int jj = 0; jj < kT; ++jj) {
            const int j = dj > 0 ? jj : kT - 1 - jj;
            for (int ii = 0; ii < kT; ++ii) {
              const int i = di > 0 ? ii : kT - 1 - ii;
              const std::size_t idx = base + std::size_t(MaterialGrid::localIndex(i, j, k));
              if (fx[idx]) continue;
              const Vec3i l = o + Vec3i(i, j, k);
              // Neighbours inside the tile are read directly, the others through the index.
              auto nb = [&](int a, int local, int sgn, int stride) -> double {
                if ((sgn < 0 && local > 0) || (sgn > 0 && local < kT - 1)) return d[std::ptrdiff_t(idx) + sgn * stride];
                Vec3i q = l;
                q[a] += sgn;
                return distAt(q);
              };
              const double a = std::min(nb(0, i, -1, 1), nb(0, i, 1, 1));
              const double b = std::min(nb(1, j, -1, kT), nb(1, j, 1, kT));
              const double c = std::min(nb(2, k, -1, kT * kT), nb(2, k, 1, kT * kT));
              if (std::min({a, b, c}) + kInvSqrt3 * h >= d[idx]) continue;
              const double x = std::min(eikonalUpdate(a, b, c, h), cap);
              if (x < d[idx]) {
                if (d[idx] - x > 1e-9 * h) changed = true;
                d[idx] = x;
              }
            }
          }
        }
      }
    }
    if (!changed) break;
  }

  // 4. Signed result, clamped to the band; then drop the tiles left entirely outside it.
  float* q = g.values.data();
  parallelBlocks(n, std::size_t(1) << 15, [&](std::size_t a, std::size_t b) {
    for (std::size_t i = a; i < b; ++i) {
      const double dd = std::min(d[i], cap);
      q[i] = float(q[i] >= 0 ? dd : -dd);
    }
  });
  pruneBand(g, ws);
  return rounds;
}

void fillBandFromMesh(const MaterialGrid& g, const TetMesh& mesh, const std::vector<float>& nodal, float fallback,
                      std::vector<float>& out, MaterialGridWorkspace& ws, int maxLayers) {
  const std::size_t n = g.values.size(), nt = g.tileCount();
  out.assign(n, fallback);
  ws.known.assign(n, 0);
  if (n == 0) return;
  std::uint8_t* known = ws.known.data();
  // 1. Mesh nodes are lattice points: copy.
  parallelBlocks(mesh.nodeCount(), 4096, [&](std::size_t a, std::size_t b) {
    for (std::size_t v = a; v < b; ++v) {
      const Vec3i& l = mesh.nodeLattice[v];
      if (!g.inBox(l)) continue;
      const std::ptrdiff_t i = g.find(l);
      if (i < 0) continue;
      out[std::size_t(i)] = nodal[v];
      known[i] = 1;
    }
  });
  // 2. Elements binned to the band tiles their bounding boxes overlap (CSR, elements ascending).
  auto tileRange = [&](std::size_t e, Vec3i& lo, Vec3i& hi) {
    const auto& t = mesh.tets[e];
    lo = mesh.nodeLattice[t[0]];
    hi = lo;
    for (int c = 1; c < 4; ++c) {
      lo = lo.cwiseMin(mesh.nodeLattice[t[c]]);
      hi = hi.cwiseMax(mesh.nodeLattice[t[c]]);
    }
  };
  std::vector<int>& off = ws.binOffset;
  std::vector<int>& list = ws.binTets;
  off.assign(nt + 1, 0);
  for (int pass = 0; pass < 2; ++pass) {
    std::vector<int> cursor;
    if (pass == 1) {
      for (std::size_t s = 0; s < nt; ++s) off[s + 1] += off[s];
      list.resize(std::size_t(off[nt]));
      cursor.assign(off.begin(), off.end() - 1);
    }
    for (std::size_t e = 0; e < mesh.tetCount(); ++e) {
      Vec3i lo, hi;
      tileRange(e, lo, hi);
      lo = lo.cwiseMax(Vec3i::Zero());
      hi = hi.cwiseMin(g.dims - Vec3i::Ones());
      for (int z = lo.z() >> 3; z <= hi.z() >> 3; ++z)
        for (int y = lo.y() >> 3; y <= hi.y() >> 3; ++y)
          for (int x = lo.x() >> 3; x <= hi.x() >> 3; ++x) {
            const int s = g.slot[std::size_t(g.tileIndex(x, y, z))];
            if (s < 0) continue;
            if (pass == 0) ++off[std::size_t(s) + 1];
            else list[std::size_t(cursor[std::size_t(s)]++)] = int(e);
          }
    }
  }
  // 3. Barycentric interpolation inside the elements, per tile in parallel: the first containing
  //    element (lowest index) sets a point, so the result does not depend on the thread count.
  parallelBlocks(nt, 4, [&](std::size_t s0, std::size_t s1) {
    for (std::size_t s = s0; s < s1; ++s) {
      const Vec3i o = tileOrigin(g, s);
      for (int q = off[s]; q < off[s + 1]; ++q) {
        const auto& t = mesh.tets[std::size_t(list[std::size_t(q)])];
        const Vec3d x0 = mesh.nodeLattice[t[0]].cast<double>();
        Eigen::Matrix3d m;
        for (int c = 0; c < 3; ++c) m.col(c) = mesh.nodeLattice[t[c + 1]].cast<double>() - x0;
        const Eigen::Matrix3d inv = m.inverse();
        Vec3i lo, hi;
        tileRange(std::size_t(list[std::size_t(q)]), lo, hi);
        lo = lo.cwiseMax(o);
        hi = hi.cwiseMin(o + Vec3i::Constant(kT - 1)).cwiseMin(g.dims - Vec3i::Ones());
        for (int z = lo.z(); z <= hi.z(); ++z)
          for (int y = lo.y(); y <= hi.y(); ++y)
            for (int x = lo.x(); x <= hi.x(); ++x) {
              const std::size_t idx = s * kP + std::size_t(MaterialGrid::localIndex(x, y, z));
              if (known[idx]) continue;
              const Vec3d w = inv * (Vec3d(x, y, z) - x0);
              const double w0 = 1.0 - w.sum();
              constexpr double tol = -1e-9;
              if (w0 < tol || w.x() < tol || w.y() < tol || w.z() < tol) continue;
              out[idx] = float(w0 * nodal[t[0]] + w.x() * nodal[t[1]] + w.y() * nodal[t[2]] + w.z() * nodal[t[3]]);
              known[idx] = 1;
            }
      }
    }
  });
  // 4. Extrapolation outward, one layer at a time: a point takes the average of its 6-neighbours filled
  //    in earlier layers. Two phases per layer (decide, then commit) keep it free of races.
  ws.next.resize(n);
  ws.nextKnown.resize(n);
  for (int layer = 1; layer <= maxLayers; ++layer) {
    std::atomic<bool> any{false};
    parallelBlocks(nt, 4, [&](std::size_t s0, std::size_t s1) {
      bool local = false;
      for (std::size_t s = s0; s < s1; ++s) {
        const Vec3i o = tileOrigin(g, s);
        for (int k = 0; k < kT; ++k)
          for (int j = 0; j < kT; ++j)
            for (int i = 0; i < kT; ++i) {
              const std::size_t idx = s * kP + std::size_t(MaterialGrid::localIndex(i, j, k));
              ws.nextKnown[idx] = 0;
              const Vec3i l = o + Vec3i(i, j, k);
              if (known[idx] || !g.inBox(l)) continue;
              double sum = 0;
              int cnt = 0;
              for (int a = 0; a < 3; ++a)
                for (int sg = -1; sg <= 1; sg += 2) {
                  Vec3i q = l;
                  q[a] += sg;
                  if (!g.inBox(q)) continue;
                  const std::ptrdiff_t qi = g.find(q);
                  if (qi < 0 || known[qi] == 0 || known[qi] > layer) continue;
                  sum += out[std::size_t(qi)];
                  ++cnt;
                }
              if (cnt == 0) continue;
              ws.next[idx] = float(sum / cnt);
              ws.nextKnown[idx] = 1;
              local = true;
            }
      }
      if (local) any.store(true, std::memory_order_relaxed);
    });
    if (!any.load()) break;
    const std::uint8_t stamp = std::uint8_t(std::min(layer + 1, 255));
    parallelBlocks(n, std::size_t(1) << 15, [&](std::size_t a, std::size_t b) {
      for (std::size_t i = a; i < b; ++i)
        if (ws.nextKnown[i]) { out[i] = ws.next[i]; known[i] = stamp; }
    });
    if (layer >= 254) break;
  }
}

}  // namespace mb
