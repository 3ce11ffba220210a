#include "engine/particles/melt_particles.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "engine/core/parallel.h"

namespace mb {

namespace {

// Lattice coordinate of material point p, clamped into the box.
Vec3i latticeCell(const MaterialGrid& g, const BccLattice& lat, const Vec3f& p) {
  const double u = lat.unit();
  Vec3i l(int(std::floor((p.x() - lat.origin.x()) / u)), int(std::floor((p.y() - lat.origin.y()) / u)),
          int(std::floor((p.z() - lat.origin.z()) / u)));
  return l.cwiseMax(Vec3i::Zero()).cwiseMin(g.dims - Vec3i::Ones());
}

std::size_t tileOf(const MaterialGrid& g, const BccLattice& lat, const Vec3f& p) {
  const Vec3i l = latticeCell(g, lat, p);
  return std::size_t(g.tileIndex(l.x() >> 3, l.y() >> 3, l.z() >> 3));
}

// The R3 sequence (Roberts 2018): x_n = frac(s + n alpha), alpha_d = 1 / g^d with g the plastic number's
// 3D analogue (g^4 = g + 1). Its points cover a cell far more evenly than independent draws, so the
// particles inside a solid count its volume with an error that comes from the cells the surface cuts only.
constexpr double kR3 = 1.2207440846057594754;
constexpr double kAlpha[3] = {1.0 / kR3, 1.0 / (kR3 * kR3), 1.0 / (kR3 * kR3 * kR3)};

}  // namespace

double sampleMaterialPhi(const MaterialGrid& g, const BccLattice& lat, const Vec3d& p) {
  const Vec3d q = (p - lat.origin) / lat.unit();
  Vec3i l;
  Vec3d f;
  for (int d = 0; d < 3; ++d) {
    const double c = std::clamp(q[d], 0.0, double(g.dims[d] - 1));
    l[d] = std::min(int(std::floor(c)), std::max(0, g.dims[d] - 2));
    f[d] = c - l[d];
  }
  double v = 0;
  for (int c = 0; c < 8; ++c) {
    const Vec3i o(c & 1, (c >> 1) & 1, c >> 2);
    const double w = (o.x() ? f.x() : 1 - f.x()) * (o.y() ? f.y() : 1 - f.y()) * (o.z() ? f.z() : 1 - f.z());
    if (w != 0) v += w * g.atClamped(l + o);
  }
  return v;
}

std::size_t seedMeltParticles(const MaterialGrid& phi, const BccLattice& lat, const GridShape& fluid,
                              const ParticleLevelSetOptions& opt, std::uint64_t key, MeltParticleArrays& out) {
  out.resize(0);
  const double dx = fluid.dx;
  const Vec3d boxLo = lat.origin, boxHi = lat.origin + lat.h0 * lat.cells.cast<double>();
  Vec3i lo, hi;
  const int n[3] = {fluid.nx, fluid.ny, fluid.nz};
  for (int d = 0; d < 3; ++d) {
    lo[d] = std::max(0, int(std::floor((boxLo[d] - fluid.origin[d]) / dx)));
    hi[d] = std::min(n[d] - 1, int(std::floor((boxHi[d] - fluid.origin[d]) / dx)));
  }
  if ((hi - lo).minCoeff() < 0) return 0;
  const int ppc = std::max(1, opt.particlesPerCell);
  const double rMin = opt.minRadiusCells * dx, rMax = opt.maxRadiusCells * dx;
  // Cells along x in parallel rows (y, z), each row's particles in its own buffer, joined in row order.
  const int rows = (hi.y() - lo.y() + 1) * (hi.z() - lo.z() + 1);
  std::vector<MeltParticleArrays> rowOut(static_cast<std::size_t>(rows));
  parallelBlocks(std::size_t(rows), 1, [&](std::size_t r0, std::size_t r1) {
    for (std::size_t r = r0; r < r1; ++r) {
      const int j = lo.y() + int(r) % (hi.y() - lo.y() + 1), k = lo.z() + int(r) / (hi.y() - lo.y() + 1);
      MeltParticleArrays& o = rowOut[r];
      for (int i = lo.x(); i <= hi.x(); ++i) {
        const Vec3d c = fluid.cellCenter(i, j, k);
        // A cell whose centre is farther out than its half diagonal holds no solid.
        if (sampleMaterialPhi(phi, lat, c) > 0.8661 * dx) continue;
        const std::uint64_t cell = std::uint64_t(i) + std::uint64_t(fluid.nx) * (std::uint64_t(j) + std::uint64_t(fluid.ny) * k);
        double s[3];
        for (int d = 0; d < 3; ++d) s[d] = particleRandom(opt.seed, key, cell, 0, std::uint32_t(d));
        const Vec3d corner = c - Vec3d::Constant(0.5 * dx);
        for (int m = 0; m < ppc; ++m) {
          Vec3d p;
          for (int d = 0; d < 3; ++d) {
            const double t = s[d] + m * kAlpha[d];
            p[d] = corner[d] + dx * (t - std::floor(t));
          }
          const double v = sampleMaterialPhi(phi, lat, p);
          if (!(v < 0)) continue;
          o.position.push_back(p.cast<float>());
          o.radius.push_back(float(std::clamp(-v, rMin, rMax)));
        }
      }
    }
  });
  // Stable counting sort by tile.
  MeltParticleArrays all;
  for (const MeltParticleArrays& o : rowOut) {
    all.position.insert(all.position.end(), o.position.begin(), o.position.end());
    all.radius.insert(all.radius.end(), o.radius.begin(), o.radius.end());
  }
  std::vector<std::uint32_t> cursor(phi.tileGridSize() + 1, 0);
  std::vector<std::uint32_t> tile(all.size());
  for (std::size_t p = 0; p < all.size(); ++p) {
    tile[p] = std::uint32_t(tileOf(phi, lat, all.position[p]));
    ++cursor[tile[p] + 1];
  }
  std::partial_sum(cursor.begin(), cursor.end(), cursor.begin());
  out.resize(all.size());
  for (std::size_t p = 0; p < all.size(); ++p) {
    const std::uint32_t q = cursor[tile[p]]++;
    out.position[q] = all.position[p];
    out.radius[q] = all.radius[p];
  }
  return out.size();
}

void indexMeltParticles(const MaterialGrid& g, const BccLattice& lat, const MeltParticleArrays& p,
                        MeltParticleIndex& index) {
  index.begin.assign(g.tileGridSize() + 1, 0);
  index.occupied.clear();
  for (std::size_t i = 0; i < p.size(); ++i) ++index.begin[tileOf(g, lat, p.position[i]) + 1];
  for (std::size_t t = 0; t < g.tileGridSize(); ++t) {
    if (index.begin[t + 1] > 0) index.occupied.push_back(std::uint32_t(t));
    index.begin[t + 1] += index.begin[t];
  }
  index.indexedSize = p.size();
  index.valid = true;
}

void findEscapedMeltParticles(const MaterialGrid& g, const BccLattice& lat, const MeltParticleArrays& p,
                              const MeltParticleIndex& index, MeltScanWorkspace& ws, std::vector<std::uint32_t>& out) {
  const std::size_t nt = index.occupied.size();
  std::vector<std::vector<std::uint32_t>>& found = ws.found;
  found.resize(nt);
  for (auto& f : found) f.clear();
  const float clampLevel = g.background * (1.0f - 1e-6f);
  const float halfDiagonal = float(0.8661 * lat.unit());
  // The largest phi of each band tile: a particle's trilinear corners lie in its tile or the next one
  // along each axis, so where those eight tiles hold no phi > 0 no particle can have left. This keeps the
  // per-particle work to the tiles the front crosses, not the whole band (which is h0 + 4 units thick).
  std::vector<float>& tileMax = ws.tileMax;
  tileMax.resize(g.tileCount());
  parallelBlocks(g.tileCount(), 16, [&](std::size_t a, std::size_t b) {
    for (std::size_t s = a; s < b; ++s) {
      const float* v = g.values.data() + s * MaterialGrid::kTilePoints;
      tileMax[s] = *std::max_element(v, v + MaterialGrid::kTilePoints);
    }
  });
  auto maxOf = [&](int tx, int ty, int tz) {
    if (tx >= g.tiles.x() || ty >= g.tiles.y() || tz >= g.tiles.z()) return -g.background;
    const std::size_t t = std::size_t(g.tileIndex(tx, ty, tz));
    const int sl = g.slot[t];
    return sl >= 0 ? tileMax[std::size_t(sl)] : (g.tileSign[t] < 0 ? -g.background : g.background);
  };
  parallelBlocks(nt, 16, [&](std::size_t a, std::size_t b) {
    for (std::size_t s = a; s < b; ++s) {
      const std::uint32_t t = index.occupied[s];
      const bool hasValues = g.slot[t] >= 0;
      if (!hasValues && g.tileSign[t] < 0) continue;  // deep inside: every particle stays
      if (hasValues) {
        const int tx = int(t % std::uint32_t(g.tiles.x())), ty = int((t / std::uint32_t(g.tiles.x())) % std::uint32_t(g.tiles.y())),
                  tz = int(t / (std::uint32_t(g.tiles.x()) * std::uint32_t(g.tiles.y())));
        float m = -g.background;
        for (int c = 0; c < 8; ++c) m = std::max(m, maxOf(tx + (c & 1), ty + ((c >> 1) & 1), tz + (c >> 2)));
        if (m <= 0) continue;  // the front has not reached these tiles
      }
      for (std::uint32_t i = index.begin[t]; i < index.begin[t + 1]; ++i) {
        if (p.radius[i] < 0) continue;
        if (hasValues) {
          // phi is a distance (1-Lipschitz): the trilinear value is at most the nearest lattice point's plus
          // half a unit diagonal, so one lookup rules out most particles of a front tile.
          const Vec3d q = (p.position[i].cast<double>() - lat.origin) / lat.unit();
          const Vec3i l(int(std::lround(q.x())), int(std::lround(q.y())), int(std::lround(q.z())));
          if (g.atClamped(l) + halfDiagonal < p.radius[i] && g.atClamped(l) < clampLevel - halfDiagonal) continue;
        }
        const double v = hasValues ? sampleMaterialPhi(g, lat, p.position[i].cast<double>()) : double(g.background);
        if (v > p.radius[i] || v >= clampLevel) found[s].push_back(i);
      }
    }
  });
  for (const auto& f : found) out.insert(out.end(), f.begin(), f.end());
}

std::size_t compactMeltParticles(const MaterialGrid& g, const BccLattice& lat, MeltParticleArrays& p,
                                 MeltParticleIndex& index) {
  std::size_t w = 0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    if (p.radius[i] < 0) continue;
    p.position[w] = p.position[i];
    p.radius[w] = p.radius[i];
    ++w;
  }
  const std::size_t removed = p.size() - w;
  p.resize(w);
  indexMeltParticles(g, lat, p, index);
  return removed;
}

}  // namespace mb
