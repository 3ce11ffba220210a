// The hybrid particle level set (Enright, Fedkiw, Ferziger, Mitchell 2002), see particle_level_set.h.
#include "engine/particles/particle_level_set.h"

#include <algorithm>
#include <atomic>
#include <cmath>

#include "engine/core/parallel.h"
#include "engine/grid/interpolate.h"

namespace mb {
namespace {

constexpr std::size_t kParticleGrain = 4096;
constexpr std::uint32_t kKeepRemoved = 0xfffffffeu;  // reseeding: a removed particle, kept but not counted

/// Sampling of phi at world points in float index space, shared by the tools.
struct PhiSampler {
  const Array3f& phi;
  float ox, oy, oz, invDx;

  PhiSampler(const GridShape& g, const Array3f& p)
      : phi(p), ox(float(g.origin.x())), oy(float(g.origin.y())),
        oz(float(g.origin.z())), invDx(float(1.0 / g.dx)) {}
  /// phi at a world point, continued linearly between the outermost cell centres and the domain's
  /// boundary (sampleCentresContinued): a particle in a film thinner than half a cell on a wall lies below
  /// the first centres, where the constant value phi_0 > 0 would put it outside its own film, so it would
  /// leave as spray (the reinitialization holds such films: PdeReinitOptions::linearGhosts).
  float at(float x, float y, float z) const { return sampleCentresContinued(phi, (x - ox) * invDx, (y - oy) * invDx, (z - oz) * invDx); }
  /// Gradient of the trilinear interpolant by central differences half a cell wide (the interpolant is
  /// only piecewise smooth, so a wider stencil gives a steadier normal for the attraction step).
  Vec3f gradient(float x, float y, float z, float dx) const {
    const float h = 0.5f * dx, inv = 1.f / (2.f * h);
    return Vec3f((at(x + h, y, z) - at(x - h, y, z)) * inv, (at(x, y + h, z) - at(x, y - h, z)) * inv,
                 (at(x, y, z + h) - at(x, y, z - h)) * inv);
  }
};

std::uint64_t mix64(std::uint64_t z) {
  // SplitMix64's finalizer (Steele, Lea, Flood 2014): a bijective avalanche of the 64-bit key.
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

bool insideDomain(const GridShape& g, const Vec3f& p) {
  const Vec3d q = (p.cast<double>() - g.origin) / g.dx;
  return q.x() >= 0 && q.y() >= 0 && q.z() >= 0 && q.x() <= g.nx && q.y() <= g.ny && q.z() <= g.nz;
}

/// Draws particle `slot` of cell (i,j,k), attracts it to its goal level and writes it at index `out`.
void makeParticle(const GridShape& g, const PhiSampler& s, const ParticleLevelSetOptions& opt,
                  std::uint64_t generation, std::uint64_t cell, int i, int j, int k, std::uint32_t slot,
                  ParticleSet& ps, std::size_t out) {
  const float dx = float(g.dx), rMin = float(opt.minRadiusCells * g.dx), rMax = float(opt.maxRadiusCells * g.dx),
              bMax = float(opt.bandCells * g.dx);
  auto rnd = [&](std::uint32_t stream) { return particleRandom(opt.seed, generation, cell, slot, stream); };
  Vec3f p(float(g.origin.x() + g.dx * (i + rnd(0))), float(g.origin.y() + g.dx * (j + rnd(1))),
          float(g.origin.z() + g.dx * (k + rnd(2))));
  float ph = s.at(p.x(), p.y(), p.z());
  const float sg = ph >= 0 ? 1.f : -1.f;
  // Enright section 3.2: the goal level is uniform in s [b_min, b_max] with b_min = r_min, so the
  // particles fill the band evenly on their own side.
  const float goal = sg * float(rMin + rnd(3) * (bMax - rMin));
  float lambda = 1.f;
  for (int it = 0; it < opt.attractionIterations; ++it) {
    Vec3f n = s.gradient(p.x(), p.y(), p.z(), dx);
    const float len = n.norm();
    if (!(len > 0)) break;
    n /= len;
    const Vec3f q = p + lambda * (goal - ph) * n;
    const float pq = s.at(q.x(), q.y(), q.z());
    if (insideDomain(g, q) && sg * pq >= rMin && sg * pq <= bMax) {
      p = q;
      ph = pq;
      break;
    }
    lambda *= 0.5f;
  }
  ps.position[out] = p;
  ps.sign[out] = std::int8_t(sg);
  ps.radius[out] = std::clamp(sg * ph, rMin, rMax);
  ps.removed[out] = 0;
}

void atomicMax(float& target, float v) {
  std::atomic_ref<float> a(target);
  float cur = a.load(std::memory_order_relaxed);
  while (v > cur && !a.compare_exchange_weak(cur, v, std::memory_order_relaxed)) {
  }
}

void atomicMin(float& target, float v) {
  std::atomic_ref<float> a(target);
  float cur = a.load(std::memory_order_relaxed);
  while (v < cur && !a.compare_exchange_weak(cur, v, std::memory_order_relaxed)) {
  }
}

/// Lower cell-centre index of the trilinear stencil around index coordinate X on an axis of n cells.
int lowerCell(float X, int n) {
  if (n <= 1) return 0;
  return std::clamp(int(std::floor(X - 0.5f)), 0, n - 2);
}

/// Particle advection works on batches of kBatch particles so that everything but the 24 corner loads
/// of a stage is a fixed-length loop over plain arrays, which the compiler turns into SIMD (SSE at the
/// baseline, wider with -march): the clamps, floors and fractions, the index arithmetic and the lerps.
constexpr int kBatch = 16;

/// One axis of n cells for a batch of index coordinates: the face grid of that axis samples at the nodes
/// (offset 0, n + 1 samples) and the other two face grids at the cell centres (offset 1/2, n samples), so
/// two (lower index, fraction) pairs per axis serve all three velocity components: 6 clamps and floors
/// per point instead of 9. Same clamping and rounding as detail::trilinearAxis (interpolate.h).
struct AxisBatch {
  int iN[kBatch], iC[kBatch];
  float fN[kBatch], fC[kBatch];
  int stepC = 1;  // 0 on a 1-cell axis: the centre samples have no upper neighbour

  void compute(const float* g, int n) {
    const float hiN = float(n);
    for (int q = 0; q < kBatch; ++q) {
      const float gn = std::min(std::max(g[q], 0.f), hiN);
      const int i = std::min(int(gn), n - 1);  // gn >= 0, so truncation is floor
      iN[q] = i;
      fN[q] = gn - float(i);
    }
    computeCentre(g, n);
  }
  /// The centre variant continued linearly to the boundary (PhiSampler::at's axes, bit for bit).
  void computeCentreLinear(const float* g, int n) {
    stepC = n > 1 ? 1 : 0;
    for (int q = 0; q < kBatch; ++q) {
      std::size_t step;
      detail::continuedCentreAxis(g[q], n, iC[q], fC[q], step, 1);
    }
  }
  /// The centre variant only (cell-centred arrays).
  void computeCentre(const float* g, int n) {
    const float hiC = float(n - 1);
    stepC = n > 1 ? 1 : 0;
    if (n <= 1) {
      for (int q = 0; q < kBatch; ++q) { iC[q] = 0; fC[q] = 0.f; }
      return;
    }
    for (int q = 0; q < kBatch; ++q) {
      const float gc = std::min(std::max(g[q] - 0.5f, 0.f), hiC);
      const int i = std::min(int(gc), n - 2);
      iC[q] = i;
      fC[q] = gc - float(i);
    }
  }
};

/// Trilinear values of one face grid for a batch: base offsets per point, corner steps per axis. Written
/// as the nested lerps of applyTrilinear, so the values equal sampleIndex's bit for bit.
void lerpBatch(const float* d, const int* i, const int* j, const int* k, int sy, int sz, int stepX, int stepY,
               int stepZ, const float* fx, const float* fy, const float* fz, float* out) {
  int off[kBatch];
  for (int q = 0; q < kBatch; ++q) off[q] = i[q] + sy * j[q] + sz * k[q];
  const std::ptrdiff_t sx = stepX, syy = std::ptrdiff_t(stepY) * sy, szz = std::ptrdiff_t(stepZ) * sz;
  float c[8][kBatch];
  for (int q = 0; q < kBatch; ++q) {
    const float* p = d + off[q];
    c[0][q] = p[0]; c[1][q] = p[sx]; c[2][q] = p[syy]; c[3][q] = p[syy + sx];
    c[4][q] = p[szz]; c[5][q] = p[szz + sx]; c[6][q] = p[szz + syy]; c[7][q] = p[szz + syy + sx];
  }
  for (int q = 0; q < kBatch; ++q) {
    const float c00 = c[0][q] + fx[q] * (c[1][q] - c[0][q]);
    const float c10 = c[2][q] + fx[q] * (c[3][q] - c[2][q]);
    const float c01 = c[4][q] + fx[q] * (c[5][q] - c[4][q]);
    const float c11 = c[6][q] + fx[q] * (c[7][q] - c[6][q]);
    const float c0 = c00 + fy[q] * (c10 - c00);
    const float c1 = c01 + fy[q] * (c11 - c01);
    out[q] = c0 + fz[q] * (c1 - c0);
  }
}

/// phi at a batch of world points (PhiSampler::at's values, bit for bit); lanes past m repeat lane 0.
void samplePhiBatch(const PhiSampler& s, const Vec3f* x, int m, float* out) {
  float X[kBatch], Y[kBatch], Z[kBatch];
  for (int q = 0; q < kBatch; ++q) {
    const Vec3f& p = x[q < m ? q : 0];
    X[q] = (p.x() - s.ox) * s.invDx;
    Y[q] = (p.y() - s.oy) * s.invDx;
    Z[q] = (p.z() - s.oz) * s.invDx;
  }
  AxisBatch ax, ay, az;
  ax.computeCentreLinear(X, s.phi.nx);
  ay.computeCentreLinear(Y, s.phi.ny);
  az.computeCentreLinear(Z, s.phi.nz);
  lerpBatch(s.phi.ptr(), ax.iC, ay.iC, az.iC, s.phi.nx, s.phi.nx * s.phi.ny, ax.stepC, ay.stepC, az.stepC, ax.fC,
            ay.fC, az.fC, out);
}

/// The MAC velocity (u, v, w trilinear on their faces, sampleMacVelocity's clamping) at a batch of points
/// in cell-index units.
struct MacBatchSampler {
  const float *pu, *pv, *pw;
  int nx, ny, nz, uy, uz, vy, vz, wy, wz;  // cell counts; row and slab strides of the face grids

  MacBatchSampler(const Array3f& u, const Array3f& v, const Array3f& w)
      : pu(u.ptr()), pv(v.ptr()), pw(w.ptr()), nx(v.nx), ny(u.ny), nz(u.nz), uy(u.nx), uz(u.nx * u.ny), vy(v.nx),
        vz(v.nx * v.ny), wy(w.nx), wz(w.nx * w.ny) {}

  void sample(const float* X, const float* Y, const float* Z, float* a, float* b, float* d) const {
    AxisBatch ax, ay, az;
    ax.compute(X, nx);
    ay.compute(Y, ny);
    az.compute(Z, nz);
    lerpBatch(pu, ax.iN, ay.iC, az.iC, uy, uz, 1, ay.stepC, az.stepC, ax.fN, ay.fC, az.fC, a);
    lerpBatch(pv, ax.iC, ay.iN, az.iC, vy, vz, ax.stepC, 1, az.stepC, ax.fC, ay.fN, az.fC, b);
    lerpBatch(pw, ax.iC, ay.iC, az.iN, wy, wz, ax.stepC, ay.stepC, 1, ax.fC, ay.fC, az.fN, d);
  }
};

}  // namespace

double particleRandom(std::uint64_t seed, std::uint64_t generation, std::uint64_t cell, std::uint32_t slot,
                      std::uint32_t stream) {
  std::uint64_t h = mix64(seed ^ 0x9e3779b97f4a7c15ULL);
  h = mix64(h ^ generation);
  h = mix64(h ^ cell);
  h = mix64(h ^ ((std::uint64_t(slot) << 8) | stream));
  return double(h >> 11) * 0x1.0p-53;  // 53 random bits -> [0,1)
}

std::size_t seedParticles(const GridShape& g, const Array3f& phi, const ParticleLevelSetOptions& opt,
                          ParticleSet& ps, ParticleWorkspace& ws) {
  ps.clear();
  reseedParticles(g, phi, opt, 0, ps, ws);
  return ps.size();
}

void advectParticles(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                     ParticleSet& ps) {
  advectPositions(g, u, v, w, dt, ps.position.data(), ps.size());
}

void advectPositions(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                     Vec3f* pos, std::size_t n) {
  const MacBatchSampler mac(u, v, w);
  const float ox = float(g.origin.x()), oy = float(g.origin.y()), oz = float(g.origin.z());
  const float invDx = float(1.0 / g.dx), dx = float(g.dx), c = float(dt / g.dx);
  static_assert(kParticleGrain % kBatch == 0, "blocks hold whole batches");
  parallelBlocks(n, kParticleGrain, [&](std::size_t lo, std::size_t hi) {
    float X[kBatch], Y[kBatch], Z[kBatch], X1[kBatch], Y1[kBatch], Z1[kBatch], X2[kBatch], Y2[kBatch], Z2[kBatch];
    float a[kBatch], b[kBatch], d[kBatch];
    for (std::size_t p0 = lo; p0 < hi; p0 += kBatch) {
      // A short last batch repeats its first particle in the unused lanes (computed, not written).
      const int m = int(std::min<std::size_t>(kBatch, hi - p0));
      for (int q = 0; q < kBatch; ++q) {
        const Vec3f& p = pos[p0 + std::size_t(q < m ? q : 0)];
        X[q] = (p.x() - ox) * invDx;
        Y[q] = (p.y() - oy) * invDx;
        Z[q] = (p.z() - oz) * invDx;
      }
      // TVD-RK3 (Shu & Osher 1988) in cell-index units, as in Enright et al. 2002 for the particles.
      mac.sample(X, Y, Z, a, b, d);
      for (int q = 0; q < kBatch; ++q) {
        X1[q] = X[q] + c * a[q];
        Y1[q] = Y[q] + c * b[q];
        Z1[q] = Z[q] + c * d[q];
      }
      mac.sample(X1, Y1, Z1, a, b, d);
      for (int q = 0; q < kBatch; ++q) {
        X2[q] = 0.75f * X[q] + 0.25f * (X1[q] + c * a[q]);
        Y2[q] = 0.75f * Y[q] + 0.25f * (Y1[q] + c * b[q]);
        Z2[q] = 0.75f * Z[q] + 0.25f * (Z1[q] + c * d[q]);
      }
      mac.sample(X2, Y2, Z2, a, b, d);
      for (int q = 0; q < m; ++q) {
        pos[p0 + q] = Vec3f(ox + dx * ((1.f / 3.f) * X[q] + (2.f / 3.f) * (X2[q] + c * a[q])),
                            oy + dx * ((1.f / 3.f) * Y[q] + (2.f / 3.f) * (Y2[q] + c * b[q])),
                            oz + dx * ((1.f / 3.f) * Z[q] + (2.f / 3.f) * (Z2[q] + c * d[q])));
      }
    }
  });
}

std::size_t correctLevelSet(const GridShape& g, const ParticleLevelSetOptions& opt, const ParticleSet& ps,
                            Array3f& phi, ParticleWorkspace& ws) {
  (void)opt;
  ws.phiPlus = phi;   // reuses the allocation once sized
  ws.phiMinus = phi;
  const PhiSampler s(g, phi);
  const float dx = float(g.dx);
  const std::size_t escaped = deterministicReduce<std::size_t>(
      ps.size(), kParticleGrain, 0,
      [&](std::size_t lo, std::size_t hi) {
        std::size_t n = 0;
        float phiP[kBatch];
        for (std::size_t p = lo; p < hi; ++p) {
          // phi at the particles a batch at a time (SIMD), then the rare escapes one by one.
          const std::size_t q = (p - lo) % kBatch;
          if (q == 0) samplePhiBatch(s, &ps.position[p], int(std::min<std::size_t>(kBatch, hi - p)), phiP);
          if (ps.removed[p]) continue;
          const float sg = ps.sign[p], r = ps.radius[p];
          const float px = ps.position[p].x(), py = ps.position[p].y(), pz = ps.position[p].z();
          if (!(sg * phiP[q] < -r)) continue;
          ++n;
          const float X = (px - s.ox) * s.invDx, Y = (py - s.oy) * s.invDx, Z = (pz - s.oz) * s.invDx;
          const int i0 = lowerCell(X, g.nx), j0 = lowerCell(Y, g.ny), k0 = lowerCell(Z, g.nz);
          const int i1 = std::min(i0 + 1, g.nx - 1), j1 = std::min(j0 + 1, g.ny - 1), k1 = std::min(k0 + 1, g.nz - 1);
          for (int k : {k0, k1})
            for (int j : {j0, j1})
              for (int i : {i0, i1}) {
                const float ddx = float(i) + 0.5f - X, ddy = float(j) + 0.5f - Y, ddz = float(k) + 0.5f - Z;
                // Enright eq. 3.2: the particle's sphere phi_p(x) = s (r - |x - x_p|).
                const float php = sg * (r - dx * std::sqrt(ddx * ddx + ddy * ddy + ddz * ddz));
                if (sg > 0) atomicMax(ws.phiPlus(i, j, k), php);
                else atomicMin(ws.phiMinus(i, j, k), php);
              }
        }
        return n;
      },
      [](std::size_t a, std::size_t b) { return a + b; });
  if (escaped == 0) return 0;
  // Enright section 3.3: take whichever rebuilt value lies closer to the interface.
  parallelBlocks(phi.size(), 1 << 14, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t c = lo; c < hi; ++c) {
      const float a = ws.phiPlus.data[c], b = ws.phiMinus.data[c];
      phi.data[c] = std::abs(a) <= std::abs(b) ? a : b;
    }
  });
  return escaped;
}

std::size_t adjustParticleRadii(const GridShape& g, const Array3f& phi, const ParticleLevelSetOptions& opt,
                                ParticleSet& ps) {
  const PhiSampler s(g, phi);
  const float rMin = float(opt.minRadiusCells * g.dx), rMax = float(opt.maxRadiusCells * g.dx),
              kill = float(opt.removeFactor);
  return deterministicReduce<std::size_t>(
      ps.size(), kParticleGrain, 0,
      [&](std::size_t lo, std::size_t hi) {
        std::size_t n = 0;
        float phiP[kBatch];
        for (std::size_t p = lo; p < hi; ++p) {
          const std::size_t q = (p - lo) % kBatch;
          if (q == 0) samplePhiBatch(s, &ps.position[p], int(std::min<std::size_t>(kBatch, hi - p)), phiP);
          if (ps.removed[p]) continue;
          // Enright eq. 3.3: r = clamp(s phi, r_min, r_max), so a particle on the wrong side takes r_min and
          // keeps correcting phi wherever it escaped by more than r_min. Removal then looks at that radius
          // (PhysBAM's order: radii first, removal by radius_fraction * r): more than 1.5 r_min = 0.15 dx
          // beyond the surface after both corrections, the particle is not one the level set can follow.
          const float d = ps.sign[p] * phiP[q];
          const float r = std::clamp(d, rMin, rMax);
          ps.radius[p] = r;
          if (d < -kill * r) { ps.removed[p] = 1; ++n; }
        }
        return n;
      },
      [](std::size_t a, std::size_t b) { return a + b; });
}

std::size_t markParticlesInLocalMaxima(const GridShape& g, const Array3f& phi, int sign, ParticleSet& ps) {
  const std::int8_t want = sign >= 0 ? 1 : -1;
  const float sg = float(want), tol = float(1e-6 * g.dx), invDx = float(1.0 / g.dx);
  const float ox = float(g.origin.x()), oy = float(g.origin.y()), oz = float(g.origin.z());
  const int nx = g.nx, ny = g.ny, nz = g.nz;
  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * std::size_t(ny);
  const float* p = phi.ptr();
  return deterministicReduce<std::size_t>(
      ps.size(), kParticleGrain, 0,
      [&](std::size_t lo, std::size_t hi) {
        std::size_t n = 0;
        for (std::size_t q = lo; q < hi; ++q) {
          if (ps.sign[q] != want || ps.removed[q]) continue;
          // r <= r_max = dx/2 and cell centres are dx apart, so the sphere can hold only the nearest one.
          const float X = (ps.position[q].x() - ox) * invDx, Y = (ps.position[q].y() - oy) * invDx, Z = (ps.position[q].z() - oz) * invDx;
          const int i = std::clamp(int(std::floor(X)), 0, nx - 1), j = std::clamp(int(std::floor(Y)), 0, ny - 1),
                    k = std::clamp(int(std::floor(Z)), 0, nz - 1);
          const float ddx = float(i) + 0.5f - X, ddy = float(j) + 0.5f - Y, ddz = float(k) + 0.5f - Z;
          const float r = ps.radius[q] * invDx;
          if (ddx * ddx + ddy * ddy + ddz * ddz > r * r) continue;
          // sign * phi of the cell is not below any of its six neighbours, and every neighbour lies in the
          // other phase (beyond the domain: no constraint), so the pocket is this one cell.
          const std::size_t c = std::size_t(i) + sy * std::size_t(j) + sz * std::size_t(k);
          const float v = sg * p[c] + tol;
          auto pocketWall = [&](std::size_t nb) { const float e = sg * p[nb]; return e < 0.f && v >= e; };
          if ((i > 0 && !pocketWall(c - 1)) || (i < nx - 1 && !pocketWall(c + 1)) || (j > 0 && !pocketWall(c - sy)) ||
              (j < ny - 1 && !pocketWall(c + sy)) || (k > 0 && !pocketWall(c - sz)) || (k < nz - 1 && !pocketWall(c + sz)))
            continue;
          ps.removed[q] = 1;
          ++n;
        }
        return n;
      },
      [](std::size_t a, std::size_t b) { return a + b; });
}

ReseedStats reseedParticles(const GridShape& g, const Array3f& phi, const ParticleLevelSetOptions& opt,
                            std::uint64_t generation, ParticleSet& ps, ParticleWorkspace& ws) {
  ReseedStats st;
  const PhiSampler s(g, phi);
  const float bMax = float(opt.bandCells * g.dx), rMax = float(opt.maxRadiusCells * g.dx);
  const std::size_t n = ps.size(), cells = g.cellCount();
  const std::int32_t perCell = opt.particlesPerCell;
  ws.cellOf.resize(n);
  parallelBlocks(n, kParticleGrain, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t p = lo; p < hi; ++p) {
      if (ps.removed[p]) { ws.cellOf[p] = kKeepRemoved; continue; }
      const float px = ps.position[p].x(), py = ps.position[p].y(), pz = ps.position[p].z();
      if (ps.sign[p] * s.at(px, py, pz) > bMax + rMax) { ws.cellOf[p] = kNoCell; continue; }
      const int i = std::clamp(int(std::floor((px - s.ox) * s.invDx)), 0, g.nx - 1);
      const int j = std::clamp(int(std::floor((py - s.oy) * s.invDx)), 0, g.ny - 1);
      const int k = std::clamp(int(std::floor((pz - s.oz) * s.invDx)), 0, g.nz - 1);
      ws.cellOf[p] = std::uint32_t(phi.index(i, j, k));
    }
  });
  // Serial in particle order: the first particlesPerCell of a cell stay, later ones go (stable, so the
  // result does not depend on the thread count), then a stable compaction.
  ws.cellCount.resize(g.nx, g.ny, g.nz, 0);
  std::size_t keep = 0;
  for (std::size_t p = 0; p < n; ++p) {
    const std::uint32_t c = ws.cellOf[p];
    if (c == kNoCell) continue;
    if (c != kKeepRemoved && ws.cellCount.data[c]++ >= perCell) continue;
    if (keep != p) {
      ps.position[keep] = ps.position[p];
      ps.radius[keep] = ps.radius[p]; ps.sign[keep] = ps.sign[p]; ps.removed[keep] = ps.removed[p];
    }
    ++keep;
  }
  for (auto& c : ws.cellCount.data) c = std::min(c, perCell);
  st.deleted = n - keep;
  // Underfull band cells: a serial prefix sum gives each cell its output range, in cell order.
  ws.cellStart.resize(cells + 1);
  std::uint64_t total = keep;
  for (std::size_t c = 0; c < cells; ++c) {
    ws.cellStart[c] = total;
    if (std::abs(phi.data[c]) < bMax) total += std::uint64_t(perCell - ws.cellCount.data[c]);
  }
  ws.cellStart[cells] = total;
  ps.resize(total);
  st.added = total - keep;
  const std::size_t slab = std::size_t(g.nx) * g.ny;
  parallelBlocks(cells, slab, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t c = lo; c < hi; ++c) {
      const std::uint64_t b = ws.cellStart[c], e = ws.cellStart[c + 1];
      if (b == e) continue;
      const int i = int(c % g.nx), j = int((c / g.nx) % g.ny), k = int(c / slab);
      const std::uint32_t first = std::uint32_t(ws.cellCount.data[c]);
      for (std::uint64_t q = b; q < e; ++q)
        makeParticle(g, s, opt, generation, c, i, j, k, first + std::uint32_t(q - b), ps, std::size_t(q));
    }
  });
  return st;
}

std::size_t compactRemovedParticles(ParticleSet& ps) {
  std::size_t keep = 0;
  const std::size_t n = ps.size();
  for (std::size_t p = 0; p < n; ++p) {
    if (ps.removed[p]) continue;
    if (keep != p) {
      ps.position[keep] = ps.position[p];
      ps.radius[keep] = ps.radius[p]; ps.sign[keep] = ps.sign[p]; ps.removed[keep] = 0;
    }
    ++keep;
  }
  ps.resize(keep);
  return n - keep;
}

}  // namespace mb
