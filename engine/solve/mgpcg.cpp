#include "engine/solve/mgpcg.h"
#include "engine/solve/cholmod_solver.h"

#include "engine/core/parallel.h"
#include "engine/grid/mask.h"

#include <Eigen/Eigenvalues>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>
#include <vector>

namespace mb {

namespace {

constexpr std::uint8_t kFluid = std::uint8_t(CellKind::Fluid);
constexpr std::uint8_t kSolid = std::uint8_t(CellKind::Solid);
constexpr std::uint8_t kAir = std::uint8_t(CellKind::Air);
constexpr std::size_t kVectorBlock = 32768;  // cells per block of the elementwise CG passes (fixed)

/// Cell-centred linear interpolation along one axis from nc = ceil(nf/2) coarse cells to nf fine cells:
/// fine 2I takes 3/4 of I and 1/4 of I-1, fine 2I+1 takes 3/4 of I and 1/4 of I+1; a partner outside the
/// domain gives its weight to I on a Wall side (constant extension, Neumann) and is 0 on an Open side
/// (the Dirichlet ghost).
struct Prolong1D {
  std::vector<int> c0, c1;
  std::vector<float> w0, w1;
};
/// The transpose: coarse I gathers fine cells start[I] .. start[I]+count[I]-1 with weights w[4I + a].
struct Restrict1D {
  std::vector<int> start, count;
  std::vector<float> w;
};

void buildTransfer1D(int nf, int nc, bool openLo, bool openHi, Prolong1D& p, Restrict1D& r) {
  p.c0.assign(std::size_t(nf), 0); p.c1.assign(std::size_t(nf), 0);
  p.w0.assign(std::size_t(nf), 0.f); p.w1.assign(std::size_t(nf), 0.f);
  for (int i = 0; i < nf; ++i) {
    const int c = i / 2, other = (i % 2 == 0) ? c - 1 : c + 1;
    p.c0[std::size_t(i)] = c;
    if (other < 0 || other >= nc) {
      // Beyond the side: a Wall extends the coarse value (Neumann), an Open side has ghost value 0.
      const bool open = other < 0 ? openLo : openHi;
      p.c1[std::size_t(i)] = c; p.w0[std::size_t(i)] = open ? 0.75f : 1.f; p.w1[std::size_t(i)] = 0.f;
    }
    else { p.c1[std::size_t(i)] = other; p.w0[std::size_t(i)] = 0.75f; p.w1[std::size_t(i)] = 0.25f; }
  }
  r.start.assign(std::size_t(nc), 0); r.count.assign(std::size_t(nc), 0); r.w.assign(4 * std::size_t(nc), 0.f);
  for (int c = 0; c < nc; ++c) {
    const int lo = std::max(0, 2 * c - 1), hi = std::min(nf - 1, 2 * c + 2);
    r.start[std::size_t(c)] = lo; r.count[std::size_t(c)] = hi - lo + 1;
  }
  for (int i = 0; i < nf; ++i) {
    const int c0 = p.c0[std::size_t(i)], c1 = p.c1[std::size_t(i)];
    r.w[4 * std::size_t(c0) + std::size_t(i - r.start[std::size_t(c0)])] += p.w0[std::size_t(i)];
    if (p.w1[std::size_t(i)] > 0.f)
      r.w[4 * std::size_t(c1) + std::size_t(i - r.start[std::size_t(c1)])] += p.w1[std::size_t(i)];
  }
}

/// One damped Jacobi sweep on a row: t = x + w D^-1 (b - A x). No mask needed: off Fluid, invDiag = b = x = 0.
void jacobiRow(int nx, float w, const float* __restrict d, const float* __restrict id, const float* __restrict b,
               const float* __restrict x, const float* __restrict ym, const float* __restrict yp,
               const float* __restrict zm, const float* __restrict zp, float* __restrict t) {
  auto cell = [&](int i, float left, float right) {
    const float nb = (left + right) + (ym[i] + yp[i]) + (zm[i] + zp[i]);
    t[i] = x[i] + w * id[i] * (b[i] - d[i] * x[i] + nb);
  };
  if (nx == 1) { cell(0, 0.f, 0.f); return; }
  cell(0, 0.f, x[1]);
  int i = 1;
  for (; i + kRowChunk <= nx - 1; i += kRowChunk)
    for (int l = 0; l < kRowChunk; ++l) {
      const int c = i + l;
      const float nb = (x[c - 1] + x[c + 1]) + (ym[c] + yp[c]) + (zm[c] + zp[c]);
      t[c] = x[c] + w * id[c] * (b[c] - d[c] * x[c] + nb);
    }
  for (; i < nx - 1; ++i) cell(i, x[i - 1], x[i + 1]);
  cell(nx - 1, x[nx - 2], 0.f);
}

/// The residual on a row: t = b - A x (0 off Fluid: b = 0 there and A x is masked by d > 0).
void residualRow(int nx, const float* __restrict d, const float* __restrict b, const float* __restrict x,
                 const float* __restrict ym, const float* __restrict yp, const float* __restrict zm,
                 const float* __restrict zp, float* __restrict t) {
  auto cell = [&](int i, float left, float right) {
    const float nb = (left + right) + (ym[i] + yp[i]) + (zm[i] + zp[i]);
    t[i] = b[i] - (d[i] > 0.f ? d[i] * x[i] - nb : 0.f);
  };
  if (nx == 1) { cell(0, 0.f, 0.f); return; }
  cell(0, 0.f, x[1]);
  int i = 1;
  for (; i + kRowChunk <= nx - 1; i += kRowChunk)
    for (int l = 0; l < kRowChunk; ++l) {
      const int c = i + l;
      const float nb = (x[c - 1] + x[c + 1]) + (ym[c] + yp[c]) + (zm[c] + zp[c]);
      t[c] = b[c] - (d[c] > 0.f ? d[c] * x[c] - nb : 0.f);
    }
  for (; i < nx - 1; ++i) cell(i, x[i - 1], x[i + 1]);
  cell(nx - 1, x[nx - 2], 0.f);
}

/// jacobiRow with face weights W (faceRowWeights): the same operations in the same order, each neighbour
/// times its face weight, so unit weights give the unit kernel's bits. The weight rows are restrict
/// parameters (wx: nx+1 x-faces; wyl/wyh, wzl/wzh: the faces below/above in y and z).
void jacobiRowWeighted(int nx, float w, const float* __restrict d, const float* __restrict id,
                       const float* __restrict b, const float* __restrict wx, const float* __restrict wyl,
                       const float* __restrict wyh, const float* __restrict wzl, const float* __restrict wzh,
                       const float* __restrict x, const float* __restrict ym, const float* __restrict yp,
                       const float* __restrict zm, const float* __restrict zp, float* __restrict t) {
  auto cell = [&](int i, float left, float right) {
    const float nb = (wx[i] * left + wx[i + 1] * right) + (wyl[i] * ym[i] + wyh[i] * yp[i]) + (wzl[i] * zm[i] + wzh[i] * zp[i]);
    t[i] = x[i] + w * id[i] * (b[i] - d[i] * x[i] + nb);
  };
  if (nx == 1) { cell(0, 0.f, 0.f); return; }
  cell(0, 0.f, x[1]);
  int i = 1;
  for (; i + kRowChunk <= nx - 1; i += kRowChunk)
#pragma GCC ivdep
    for (int l = 0; l < kRowChunk; ++l) {  // (without ivdep GCC 12 -O2 leaves this chunk scalar)
      const int c = i + l;
      const float nb = (wx[c] * x[c - 1] + wx[c + 1] * x[c + 1]) + (wyl[c] * ym[c] + wyh[c] * yp[c]) +
                       (wzl[c] * zm[c] + wzh[c] * zp[c]);
      t[c] = x[c] + w * id[c] * (b[c] - d[c] * x[c] + nb);
    }
  for (; i < nx - 1; ++i) cell(i, x[i - 1], x[i + 1]);
  cell(nx - 1, x[nx - 2], 0.f);
}

/// residualRow with face weights (as jacobiRowWeighted).
void residualRowWeighted(int nx, const float* __restrict d, const float* __restrict b, const float* __restrict wx,
                         const float* __restrict wyl, const float* __restrict wyh, const float* __restrict wzl,
                         const float* __restrict wzh, const float* __restrict x, const float* __restrict ym,
                         const float* __restrict yp, const float* __restrict zm, const float* __restrict zp,
                         float* __restrict t) {
  auto cell = [&](int i, float left, float right) {
    const float nb = (wx[i] * left + wx[i + 1] * right) + (wyl[i] * ym[i] + wyh[i] * yp[i]) + (wzl[i] * zm[i] + wzh[i] * zp[i]);
    t[i] = b[i] - (d[i] > 0.f ? d[i] * x[i] - nb : 0.f);
  };
  if (nx == 1) { cell(0, 0.f, 0.f); return; }
  cell(0, 0.f, x[1]);
  int i = 1;
  for (; i + kRowChunk <= nx - 1; i += kRowChunk)
    for (int l = 0; l < kRowChunk; ++l) {
      const int c = i + l;
      const float nb = (wx[c] * x[c - 1] + wx[c + 1] * x[c + 1]) + (wyl[c] * ym[c] + wyh[c] * yp[c]) +
                       (wzl[c] * zm[c] + wzh[c] * zp[c]);
      t[c] = b[c] - (d[c] > 0.f ? d[c] * x[c] - nb : 0.f);
    }
  for (; i < nx - 1; ++i) cell(i, x[i - 1], x[i + 1]);
  cell(nx - 1, x[nx - 2], 0.f);
}

/// Coarse face weights, the rediscretization of the variable-coefficient operator (McAdams, Sifakis, Teran
/// 2010 rediscretize each level; the weights are averaged here). Coarse face I of an axis sits on fine face
/// p = 2I of that axis (the fine domain side for the last face of an odd size) and covers 2 x 2 fine faces
/// across it; its weight is the mean of those 4 (fine faces beyond the grid, odd sizes, count 0), each taken
/// as the full weighting 1/4 w_{p-1} + 1/2 w_p + 1/4 w_{p+1} along the axis (renormalised at the sides), or
/// 0 if w_p = 0 (a closed face on a coarse face stays closed). Full weighting rather than w_p alone: a
/// density jump then moves smoothly between levels instead of snapping to the even faces; measured with a
/// 1:1000 sphere (tests/solve/mgpcg_test.cpp) 11-19 MGPCG iterations instead of 24-37. Unit fine weights
/// give unit coarse weights exactly. Parallel over coarse rows.
void coarsenFaceWeights(const FaceWeights& f, int fnx, int fny, int fnz, int cnx, int cny, int cnz, bool snapClosed,
                        FaceWeights& c) {
  auto ensure = [](Array3f& a, int x, int y, int z) {
    if (!(a.nx == x && a.ny == y && a.nz == z && a.size() == std::size_t(x) * y * z)) a.resize(x, y, z, 0.0f);
  };
  ensure(c.x, cnx + 1, cny, cnz);
  ensure(c.y, cnx, cny + 1, cnz);
  ensure(c.z, cnx, cny, cnz + 1);
  // One axis (`normal`, with fnNormal fine cells along it): fine faces fa -> coarse faces ca.
  auto one = [snapClosed](const Array3f& fa, Array3f& ca, int normal, int fnNormal) {
    const int cx = ca.nx, cy = ca.ny, cz = ca.nz;
    const int fdim[3] = {fa.nx, fa.ny, fa.nz};
    const std::size_t step = normal == 0 ? 1 : (normal == 1 ? std::size_t(fa.nx) : std::size_t(fa.nx) * fa.ny);
    parallelBlocks(std::size_t(cy) * cz, poissonRowGrain(fa.nx), [&](std::size_t r0, std::size_t r1) {
      for (std::size_t r = r0; r < r1; ++r) {
        const int J = int(r % std::size_t(cy)), K = int(r / std::size_t(cy));
        float* out = ca.ptr() + r * std::size_t(cx);
        // Where every fine face the row reads weighs 1 (most rows: a solid or a sheet touches few), every
        // coarse face of it weighs 1 exactly (the weighted means of ones): one vectorizable scan of those
        // fine rows instead of the per-face loop below.
        {
          const int loY = normal == 1 ? std::min(2 * J, fnNormal) : 2 * J, loZ = normal == 2 ? std::min(2 * K, fnNormal) : 2 * K;
          // Along the normal the faces below and above are read too (the full weighting).
          const int b0 = normal == 1 ? std::max(loY - 1, 0) : loY, b1 = std::min(loY + 2, fa.ny);
          const int c0 = normal == 2 ? std::max(loZ - 1, 0) : loZ, c1 = std::min(loZ + 2, fa.nz);
          bool unit = true;
          for (int cc = c0; cc < c1 && unit; ++cc)
            for (int bb = b0; bb < b1 && unit; ++bb) {
              const float* row = &fa(0, bb, cc);
              bool ok = true;
              for (int i = 0; i < fa.nx; ++i) ok &= row[i] == 1.0f;
              unit = ok;
            }
          if (unit) {
            std::fill(out, out + cx, 1.0f);
            continue;
          }
        }
        for (int I = 0; I < cx; ++I) {
          const int idx[3] = {I, J, K};
          int lo[3], n[3];
          for (int a = 0; a < 3; ++a) {
            if (a == normal) { lo[a] = std::min(2 * idx[a], fnNormal); n[a] = 1; }
            else { lo[a] = 2 * idx[a]; n[a] = std::min(2, fdim[a] - lo[a]); }
          }
          // Fixed order: (w00 + w10) + (w01 + w11) over the two transverse axes.
          float part[2] = {0.0f, 0.0f};
          for (int ck = 0; ck < n[2]; ++ck)
            for (int cj = 0; cj < n[1]; ++cj)
              for (int ci = 0; ci < n[0]; ++ci) {
                const float* w = &fa(lo[0] + ci, lo[1] + cj, lo[2] + ck);
                float v = 0.0f;
                // A closed fine face inside the coarse cell below (between its children) closes this face.
                const bool lowerClosed = snapClosed && lo[normal] > 0 && *(w - step) == 0.0f;
                if (w[0] > 0.0f && !lowerClosed) {
                  float sum = 0.5f * w[0], len = 0.5f;
                  if (lo[normal] > 0) { sum += 0.25f * *(w - step); len += 0.25f; }
                  if (lo[normal] < fnNormal) { sum += 0.25f * *(w + step); len += 0.25f; }
                  v = sum / len;
                }
                part[normal == 2 ? cj : ck] += v;  // the outer transverse axis picks the partial sum
              }
          // The mean over the fine faces present: a coarse cell on the far side of an odd axis covers one
          // fine cell, so its faces cover 2 or 1 fine faces, not 4 (a fixed 1/4 halved their weights and put
          // a density jump on the whole far boundary layer of the coarse levels).
          const int count = n[0] * n[1] * n[2];
          out[I] = count == 4 ? 0.25f * (part[0] + part[1]) : (part[0] + part[1]) / float(count);
        }
      }
    });
  };
  one(f.x, c.x, 0, fnx);
  one(f.y, c.y, 1, fny);
  one(f.z, c.z, 2, fnz);
}

/// line[0..n) += w * row[0..n), chunked for the vectorizer.
inline void axpyLine(int n, float w, const float* __restrict row, float* __restrict line) {
  int i = 0;
  for (; i + kRowChunk <= n; i += kRowChunk)
    for (int l = 0; l < kRowChunk; ++l) line[i + l] += w * row[i + l];
  for (; i < n; ++i) line[i] += w * row[i];
}

/// A per-thread scratch line (grows once, then reused: no allocation in steady state).
float* scratchLine(std::size_t n) {
  static thread_local std::vector<float> line;
  if (line.size() < n) line.resize(n);
  return line.data();
}

/// A per-thread line of kind masks for the coarsening (grows once, then reused).
std::uint8_t* scratchMask(std::size_t n) {
  static thread_local std::vector<std::uint8_t> line;
  if (line.size() < n) line.resize(n);
  return line.data();
}

}  // namespace

struct MgpcgSolver::Impl {
  struct Level {
    PoissonSystem sys;
    Array3f x, b, t;           // iterate, right-hand side, scratch (residual / Jacobi back buffer)
    Prolong1D px, py, pz;      // transfer to the next coarser level (unused on the coarsest)
    Restrict1D rx, ry, rz;
    // Boundary-smoothing band: x-runs of Fluid cells [i0, i0 + len) of row (j, k), in index order.
    struct BandRun {
      std::uint32_t c0;       // linear index of the run's first cell
      std::uint16_t i0, len;  // first x and length
      std::uint16_t j, k;
    };
    std::vector<BandRun> band;
    bool hasBand() const { return !band.empty(); }
    std::vector<std::uint8_t> bandMask, bandScratch;  // buildBand's masks, kept between setups
    std::vector<std::uint8_t> bandRowSolid;           // per row: holds a Solid cell (buildBand)
    // Transfers to the next coarser level near closed faces: P's weight of coarse cell `coarse` for fine
    // cell `fine` changes by dw (and R = P^T / 2 with it), so that no fine cell interpolates from a coarse
    // cell on the far side of a closed face (buildTransferFix).
    struct TransferFix {
      std::uint32_t fine, coarse;
      float dw;
    };
    std::vector<TransferFix> fix;
  };
  MgpcgOptions opt;
  std::vector<Level> levels;
  std::vector<Array3u8> coarseKinds;  // coarseKinds[l]: the kinds of level l + 1 (reused between setups)
  // The coarsest level's pattern at the last factorization: when a new setup gives the same coarsest kinds
  // (and no ghost-fluid diagonal there), its matrix is the same and the factor is kept.
  Array3u8 factoredKind;
  DomainBoundary factoredBoundary{};
  float factoredGhostWeight = 0.0f;
  bool factoredWeighted = false;
  FaceWeights factoredWeights;  // the coarsest level's weights at the last factorization (<= ~512 cells)
  bool factorValid = false;
  int factorizations = 0;
  // The finest level's diagonal before the ghost fluid (Air faces at weight 1), for ghostFluidSmoothing.
  Array3f plainDiag;
  void ghostFluidSmoothing();
  // Coarsest level: reduced SPD matrix (one pinned cell per enclosed component), factored at setup.
  CholmodSolver coarse;  // the coarsest level's exact solve (SuiteSparse), factored once at setup
  std::vector<std::size_t> coarseCells;  // unknown -> cell
  std::vector<double> coarseB, coarseX;
  std::vector<LowRankTerm> lowRank;  // J^T C J terms of the operator (Fluid columns only)
  // Enclosed components the terms reach (a pocket a sheet or a body closes): their constants are no longer
  // in the operator's null space, except the combinations u = sum n_c e_c with J u = 0 (G n = 0, G_cd =
  // sum_t (J_t e_c)^T C_t (J_t e_d)). `coupled` lists the components, `coupledPinv` is G's pseudo-inverse
  // (row-major), `coupledNull` an orthogonal (in the cell inner product) basis of the null combinations.
  std::vector<int> coupled;
  std::vector<double> coupledPinv;
  std::vector<std::vector<double>> coupledNull;
  std::vector<std::int32_t> cellEnclosed;  // scratch of setLowRankComponents: each cell's enclosed component
  // CG vectors.
  Array3d r, p, q;
  std::vector<double> partials;
  bool ready = false;

  /// Deterministic sum of fn(begin, end) over fixed blocks of [0, n), partials kept in a reused buffer.
  template <class Fn>
  double blockSum(std::size_t n, std::size_t block, const Fn& fn) {
    const std::size_t nb = (n + block - 1) / block;
    if (partials.size() < nb) partials.resize(nb);
    parallelFor(nb, [&](std::size_t bi) { partials[bi] = fn(bi * block, std::min(n, (bi + 1) * block)); });
    double acc = 0.0;
    for (std::size_t bi = 0; bi < nb; ++bi) acc += partials[bi];
    return acc;
  }

  /// The same for two sums at once (one pass over the data).
  template <class Fn>
  void blockSum2(std::size_t n, std::size_t block, double& outA, double& outB, const Fn& fn) {
    const std::size_t nb = (n + block - 1) / block;
    if (partials.size() < 2 * nb) partials.resize(2 * nb);
    parallelFor(nb, [&](std::size_t bi) {
      fn(bi * block, std::min(n, (bi + 1) * block), partials[2 * bi], partials[2 * bi + 1]);
    });
    outA = 0.0; outB = 0.0;
    for (std::size_t bi = 0; bi < nb; ++bi) { outA += partials[2 * bi]; outB += partials[2 * bi + 1]; }
  }

  void buildCoarseSolver();
  void updateCoarseSolver();  // buildCoarseSolver() unless the coarsest matrix is the factored one
  void coarseSolve(Level& L);
  void smooth(Level& L, int sweeps, bool fromZero);
  void buildBand(Level& L, int radius);
  void buildTransferFix(Level& fine, const Level& coarseL, const FaceWeights* effective);
  // The finest level's face weights with every face of a Solid cell closed, when it has Solid cells: what
  // its coarsening and transfers see, so that a thin solid stays a wall on the coarse levels as a sheet does.
  FaceWeights solidClosed;
  std::vector<std::uint8_t> fixRows, rowHasSolid;  // buildTransferFix's rows to scan, rows holding a Solid cell
  std::vector<std::vector<Level::TransferFix>> fixParts;  // buildTransferFix's per-row lists (kept)
  std::vector<std::uint8_t> solidClosedRowSet;     // rows of solidClosed holding anything but ones
  bool buildSolidClosedWeights();
  void bandSmooth(Level& L, int sweeps, bool forward);
  void residual(Level& L);
  void restrictTo(Level& fine, Level& coarseL);
  void prolongAdd(Level& coarseL, Level& fine);
  void vcycle(std::size_t l);
  void precondition();  // levels[0].b -> levels[0].x
};

void MgpcgSolver::Impl::buildCoarseSolver() {
  Level& L = levels.back();
  const PoissonSystem& s = L.sys;
  std::vector<std::uint8_t> pinned(s.cellCount(), 0);
  for (int c = 0; c < s.enclosedComponentCount(); ++c)
    pinned[s.enclosedRuns[s.enclosedOffsets[std::size_t(c)]].begin] = 1;
  std::vector<int> unknown(s.cellCount(), -1);
  coarseCells.clear();
  for (std::size_t c = 0; c < s.cellCount(); ++c)
    if (s.isFluid(c) && !pinned[c]) { unknown[c] = int(coarseCells.size()); coarseCells.push_back(c); }
  const int n = int(coarseCells.size());
  std::vector<SparseEntry> trip;
  trip.reserve(std::size_t(n) * 7);
  const std::size_t sy = std::size_t(s.nx), sz = std::size_t(s.nx) * s.ny;
  for (int u = 0; u < n; ++u) {
    const std::size_t c = coarseCells[std::size_t(u)];
    const int i = int(c % sy), j = int((c / sy) % std::size_t(s.ny)), k = int(c / sz);
    trip.push_back({u, u, double(s.diag.data[c])});
    // Off-diagonals -w_f (the level's weighted operator), -1 without weights; closed faces add nothing.
    float w6[6] = {1.f, 1.f, 1.f, 1.f, 1.f, 1.f};
    if (s.weighted) {
      const FaceRowWeights W = faceRowWeights(s, c / sy);
      w6[0] = W.x[i]; w6[1] = W.x[i + 1]; w6[2] = W.ylo[i]; w6[3] = W.yhi[i]; w6[4] = W.zlo[i]; w6[5] = W.zhi[i];
    }
    auto nb = [&](bool inside, std::size_t m, float wf) {
      if (inside && unknown[m] >= 0 && wf > 0.0f) trip.push_back({u, unknown[m], -double(wf)});
    };
    nb(i > 0, c - 1, w6[0]); nb(i < s.nx - 1, c + 1, w6[1]);
    nb(j > 0, c - sy, w6[2]); nb(j < s.ny - 1, c + sy, w6[3]);
    nb(k > 0, c - sz, w6[4]); nb(k < s.nz - 1, c + sz, w6[5]);
  }
  coarseB.assign(std::size_t(n), 0.0);
  coarseX.assign(std::size_t(n), 0.0);
  ++factorizations;
  if (n > 0 && !coarse.factor(n, trip))
    throw std::runtime_error("MGPCG setup: coarsest-level factorization failed");
}

void MgpcgSolver::Impl::updateCoarseSolver() {
  const PoissonSystem& s = levels.back().sys;
  // A coarse level's diagonal is a function of its kinds, the sides and the Open-ghost weight only; the
  // finest level (when it is the coarsest) may carry the ghost-fluid diagonal, so it is always refactored.
  // With weights, the coarsest level's (coarsened) weights must also be the factored ones.
  const bool same = factorValid && !s.ghostFluid && levels.size() > 1 && factoredKind.nx == s.nx &&
                    factoredKind.ny == s.ny && factoredKind.nz == s.nz && factoredBoundary == s.boundary &&
                    factoredGhostWeight == s.openGhostWeight && factoredKind.data == s.kind.data &&
                    factoredWeighted == s.weighted &&
                    (!s.weighted || (factoredWeights.x.data == s.weights.x.data &&
                                     factoredWeights.y.data == s.weights.y.data &&
                                     factoredWeights.z.data == s.weights.z.data));
  if (same) return;
  factorValid = false;
  buildCoarseSolver();
  factoredKind = s.kind;
  factoredBoundary = s.boundary;
  factoredGhostWeight = s.openGhostWeight;
  factoredWeighted = s.weighted;
  factoredWeights = s.weights;
  factorValid = true;
}

void MgpcgSolver::Impl::coarseSolve(Level& L) {
  // S = Pi E A_red^{-1} E^T Pi: symmetric, exact on the range of A.
  removeEnclosedMeans(L.sys, L.b.ptr());
  std::fill(L.x.data.begin(), L.x.data.end(), 0.0f);
  const std::size_t n = coarseCells.size();
  if (n == 0) return;
  for (std::size_t u = 0; u < n; ++u) coarseB[u] = double(L.b.data[coarseCells[u]]);
  coarse.solve(coarseB.data(), coarseX.data());
  for (std::size_t u = 0; u < n; ++u) L.x.data[coarseCells[u]] = float(coarseX[u]);
  removeEnclosedMeans(L.sys, L.x.ptr());
}

void MgpcgSolver::Impl::smooth(Level& L, int sweeps, bool fromZero) {
  const PoissonSystem& s = L.sys;
  const float w = opt.jacobiWeight;
  const std::size_t rows = std::size_t(s.ny) * s.nz, grain = poissonRowGrain(s.nx);
  int done = 0;
  if (fromZero && sweeps > 0) {
    // From x = 0 the first damped Jacobi sweep is x = w D^-1 b.
    const float* b = L.b.ptr();
    const float* id = s.invDiag.ptr();
    float* x = L.x.ptr();
    parallelBlocks(s.cellCount(), kVectorBlock, [&](std::size_t a, std::size_t e) {
      for (std::size_t c = a; c < e; ++c) x[c] = w * id[c] * b[c];
    });
    done = 1;
  }
  for (; done < sweeps; ++done) {
    const float* b = L.b.ptr();
    const float* id = s.invDiag.ptr();
    const float* x = L.x.ptr();
    float* t = L.t.ptr();
    const float* d = s.diag.ptr();
    // The branch stays outside the row loops: the unit loop is then the one it was before weights.
    if (s.weighted)
      parallelBlocks(rows, grain, [&](std::size_t r0, std::size_t r1) {
        for (std::size_t r = r0; r < r1; ++r) {
          const StencilRow<float> R = stencilRow(s, x, r);
          const std::size_t o = R.base;
          if (s.rowUnit[r]) { jacobiRow(s.nx, w, d + o, id + o, b + o, R.c, R.ym, R.yp, R.zm, R.zp, t + o); continue; }
          const FaceRowWeights W = faceRowWeights(s, r);
          jacobiRowWeighted(s.nx, w, d + o, id + o, b + o, W.x, W.ylo, W.yhi, W.zlo, W.zhi, R.c, R.ym, R.yp, R.zm, R.zp,
                            t + o);
        }
      });
    else
      parallelBlocks(rows, grain, [&](std::size_t r0, std::size_t r1) {
        for (std::size_t r = r0; r < r1; ++r) {
          const StencilRow<float> R = stencilRow(s, x, r);
          const std::size_t o = R.base;
          jacobiRow(s.nx, w, d + o, id + o, b + o, R.c, R.ym, R.yp, R.zm, R.zp, t + o);
        }
      });
    std::swap(L.x.data, L.t.data);
  }
}

// Where a closed face lies inside a coarse cell (between its children 2I and 2I + 1 along an axis), the
// coarse levels take it on the coarse cell's upper face (coarsenFaceWeights), so coarse cell I stands for
// its lower child's side. A fine cell then interpolates along that axis only from the coarse cells whose
// side it reaches without crossing a closed face: 3/4, 1/4 when both do, the one that does alone otherwise.
// Per axis from the faces at the fine cell's own transverse position; the product over the axes replaces
// the trilinear weights, and only the differences are kept.
bool MgpcgSolver::Impl::buildSolidClosedWeights() {
  const PoissonSystem& s = levels[0].sys;
  const int nx = s.nx, ny = s.ny, nz = s.nz;
  const std::size_t sy = std::size_t(nx), rows = std::size_t(ny) * nz;
  const std::uint8_t* kind = s.kind.ptr();
  rowHasSolid.resize(rows);
  const std::size_t solidRows = deterministicReduce<std::size_t>(rows, poissonRowGrain(nx), 0, [&](std::size_t r0, std::size_t r1) {
    std::size_t count = 0;
    for (std::size_t r = r0; r < r1; ++r) {
      const std::uint8_t* kr = kind + r * sy;
      std::uint8_t any = 0;
      for (int i = 0; i < nx; ++i) any |= std::uint8_t(kr[i] == kSolid);
      rowHasSolid[r] = any;
      count += any;
    }
    return count;
  }, [](std::size_t a, std::size_t b) { return a + b; });
  if (solidRows == 0) return false;
  bool fresh = solidClosedRowSet.size() != rows;
  auto ensure = [&fresh](Array3f& a, int x, int y, int z) {
    if (a.nx == x && a.ny == y && a.nz == z && a.size() == std::size_t(x) * y * z) return;
    a.resize(x, y, z, 0.0f);
    fresh = true;
  };
  ensure(solidClosed.x, nx + 1, ny, nz);
  ensure(solidClosed.y, nx, ny + 1, nz);
  ensure(solidClosed.z, nx, ny, nz + 1);
  if (fresh) solidClosedRowSet.assign(rows, 1);
  // Face q of a row along x, and the y- and z-faces below each cell of a row (plus the top layers). A row
  // whose faces all come out 1 (no Solid cell in it or in the rows below it along y and z, all its weights
  // 1) is only written if it held something else before: most rows of a large grid are not touched.
  auto solidAt = [&](int i, int j, int k) { return kind[std::size_t(i) + sy * (std::size_t(j) + std::size_t(ny) * k)] == kSolid; };
  parallelBlocks(std::size_t(ny + 1) * std::size_t(nz + 1), 64, [&](std::size_t r0, std::size_t r1) {
    for (std::size_t q = r0; q < r1; ++q) {
      const int j = int(q % std::size_t(ny + 1)), k = int(q / std::size_t(ny + 1));
      if (j < ny && k < nz) {
        const std::size_t r = std::size_t(j) + std::size_t(ny) * std::size_t(k);
        const bool need = rowHasSolid[r] || (j > 0 && rowHasSolid[r - 1]) || (k > 0 && rowHasSolid[r - std::size_t(ny)]) ||
                          (s.weighted && !s.rowUnit[r]);
        if (!need) {
          if (solidClosedRowSet[r]) {
            std::fill_n(&solidClosed.x(0, j, k), nx + 1, 1.0f);
            std::fill_n(&solidClosed.y(0, j, k), nx, 1.0f);
            std::fill_n(&solidClosed.z(0, j, k), nx, 1.0f);
          }
          solidClosedRowSet[r] = 0;
          continue;
        }
        solidClosedRowSet[r] = 1;
      }
      if (j < ny && k < nz)
        for (int i = 0; i <= nx; ++i) {
          const float w = s.weighted ? s.weights.x(i, j, k) : 1.0f;
          const bool closed = (i > 0 && solidAt(i - 1, j, k)) || (i < nx && solidAt(i, j, k));
          solidClosed.x(i, j, k) = closed ? 0.0f : w;
        }
      if (k < nz)
        for (int i = 0; i < nx; ++i) {
          const float w = s.weighted ? s.weights.y(i, j, k) : 1.0f;
          const bool closed = (j > 0 && solidAt(i, j - 1, k)) || (j < ny && solidAt(i, j, k));
          solidClosed.y(i, j, k) = closed ? 0.0f : w;
        }
      if (j < ny)
        for (int i = 0; i < nx; ++i) {
          const float w = s.weighted ? s.weights.z(i, j, k) : 1.0f;
          const bool closed = (k > 0 && solidAt(i, j, k - 1)) || (k < nz && solidAt(i, j, k));
          solidClosed.z(i, j, k) = closed ? 0.0f : w;
        }
    }
  });
  return true;
}

void MgpcgSolver::Impl::buildTransferFix(Level& fine, const Level& coarseL, const FaceWeights* effective) {
  fine.fix.clear();
  const PoissonSystem& s = fine.sys;
  if (!opt.closedFaceTransfers || (!s.weighted && !effective)) return;
  const FaceWeights& W = effective ? *effective : s.weights;
  const int nx = s.nx, ny = s.ny, nz = s.nz;
  const int cnx = coarseL.sys.nx, cny = coarseL.sys.ny;
  const std::size_t sy = std::size_t(nx), rows = std::size_t(ny) * nz;
  const std::uint8_t* kind = s.kind.ptr();
  const Array3f* fw[3] = {&W.x, &W.y, &W.z};
  const int n[3] = {nx, ny, nz};
  const Prolong1D* P[3] = {&fine.px, &fine.py, &fine.pz};
  // The rows to look at. A cell reads its own faces and, along y and z, the face below its lower
  // neighbour (a face of the rows below): rows whose faces and those rows' faces all weigh 1 need nothing;
  // with Solid cells closing faces, the rows within two of a row holding one.
  fixRows.assign(rows, 0);
  if (s.weighted)
    for (std::size_t r = 0; r < rows; ++r) {
      const int j = int(r % std::size_t(ny)), k = int(r / std::size_t(ny));
      fixRows[r] = !(s.rowUnit[r] && (j == 0 || s.rowUnit[r - 1]) && (k == 0 || s.rowUnit[r - std::size_t(ny)]));
    }
  if (effective)
    for (std::size_t r = 0; r < rows; ++r) {
      if (!rowHasSolid[r]) continue;
      const int j = int(r % std::size_t(ny)), k = int(r / std::size_t(ny));
      for (int dk = -2; dk <= 2; ++dk)
        for (int dj = -2; dj <= 2; ++dj) {
          const int jj = j + dj, kk = k + dk;
          if (jj >= 0 && jj < ny && kk >= 0 && kk < nz) fixRows[std::size_t(jj) + std::size_t(ny) * kk] = 1;
        }
    }
  // Per row in parallel, joined in row order: the serial scan's list.
  collectInOrder(rows, fixParts, fine.fix, [&](std::size_t r, std::vector<Level::TransferFix>& list) {
    if (!fixRows[r]) return;
    const int j = int(r % std::size_t(ny)), k = int(r / std::size_t(ny));
    for (int i = 0; i < nx; ++i) {
      const std::size_t c = r * sy + std::size_t(i);
      if (kind[c] != kFluid) continue;
      const int idx[3] = {i, j, k};
      int cc[3][2];
      float wOld[3][2], wNew[3][2];
      bool changed = false;
      for (int a = 0; a < 3; ++a) {
        const Prolong1D& p = *P[a];
        const int m = idx[a];
        cc[a][0] = p.c0[std::size_t(m)];
        cc[a][1] = p.c1[std::size_t(m)];
        wOld[a][0] = wNew[a][0] = p.w0[std::size_t(m)];
        wOld[a][1] = wNew[a][1] = p.w1[std::size_t(m)];
        if (p.w1[std::size_t(m)] == 0.0f) continue;  // beyond a side: as the tables have it
        // The weight of the fine face at position q along axis a (between cells q - 1 and q), here.
        auto open = [&](int q) {
          if (q <= 0 || q >= n[a]) return false;
          int f[3] = {i, j, k};
          f[a] = q;
          return (*fw[a])(f[0], f[1], f[2]) > 0.0f;
        };
        bool ownOk, otherOk;
        if ((m & 1) == 0) { ownOk = true; otherOk = open(m) && open(m - 1); }
        else { ownOk = open(m); otherOk = open(m + 1); }
        if (ownOk == otherOk) continue;  // both reachable, or neither (a cell between two closed faces)
        if (ownOk) { wNew[a][0] = wOld[a][0] + wOld[a][1]; wNew[a][1] = 0.0f; }
        else { wNew[a][0] = 0.0f; wNew[a][1] = wOld[a][0] + wOld[a][1]; }
        changed = true;
      }
      if (!changed) continue;
      // Differences of the eight products, merged where two corners name the same coarse cell.
      std::pair<std::uint32_t, float> d[8];
      int nd = 0;
      for (int c2 = 0; c2 < 2; ++c2)
        for (int b = 0; b < 2; ++b)
          for (int a0 = 0; a0 < 2; ++a0) {
            const float dw = wNew[0][a0] * wNew[1][b] * wNew[2][c2] - wOld[0][a0] * wOld[1][b] * wOld[2][c2];
            const std::uint32_t C = std::uint32_t(std::size_t(cc[0][a0]) + std::size_t(cnx) * (std::size_t(cc[1][b]) + std::size_t(cny) * std::size_t(cc[2][c2])));
            int q = 0;
            while (q < nd && d[q].first != C) ++q;
            if (q == nd) d[nd++] = {C, dw};
            else d[q].second += dw;
          }
      for (int q = 0; q < nd; ++q)
        if (d[q].second != 0.0f) list.push_back({std::uint32_t(c), d[q].first, d[q].second});
    }
  });
}

void MgpcgSolver::Impl::buildBand(Level& L, int radius) {
  L.band.clear();
  const PoissonSystem& s = L.sys;
  if (radius < 0 || std::max({s.nx, s.ny, s.nz}) > 65535) return;  // (16-bit coordinates)
  const int nx = s.nx, ny = s.ny, nz = s.nz;
  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * std::size_t(ny), rows = std::size_t(ny) * nz;
  std::vector<std::uint8_t>& mask = L.bandMask;
  if (mask.size() != s.cellCount()) mask.assign(s.cellCount(), 0);
  const std::uint8_t* kind = s.kind.ptr();
  const bool weighted = s.weighted;
  // Which rows hold a Solid cell: a row whose faces all weigh 1 and that neither holds nor touches one has
  // no seed (most rows of a smoke), which the seed pass then skips without looking at its cells.
  std::vector<std::uint8_t>& rowSolid = L.bandRowSolid;
  rowSolid.resize(rows);
  parallelBlocks(rows, 256, [&](std::size_t r0, std::size_t r1) {
    for (std::size_t r = r0; r < r1; ++r) {
      const std::uint8_t* kr = kind + r * sy;
      std::uint8_t any = 0;
      for (int i = 0; i < nx; ++i) any |= std::uint8_t(kr[i] == kSolid);
      rowSolid[r] = any;
    }
  });
  // 1. The seeds: Fluid cells with a face to a Solid cell (a Neumann wall inside the grid, which the coarse
  //    levels see only where a whole block is Solid), or with a face of weight != 1 to another Fluid cell.
  //    Each cell looks at its own faces: no races.
  const std::size_t seeds = deterministicReduce<std::size_t>(rows, poissonRowGrain(nx), 0, [&](std::size_t r0, std::size_t r1) {
    std::size_t count = 0;
    for (std::size_t r = r0; r < r1; ++r) {
      const int j = int(r % std::size_t(ny)), k = int(r / std::size_t(ny));
      std::uint8_t* out = mask.data() + r * sy;
      const bool unitRow = !weighted || s.rowUnit[r];
      const bool solidNear = rowSolid[r] || (j > 0 && rowSolid[r - 1]) || (j < ny - 1 && rowSolid[r + 1]) ||
                             (k > 0 && rowSolid[r - std::size_t(ny)]) || (k < nz - 1 && rowSolid[r + std::size_t(ny)]);
      if (unitRow && !solidNear) { std::fill(out, out + nx, std::uint8_t(0)); continue; }
      const float* fx = weighted ? s.weights.x.ptr() + r * (sy + 1) : nullptr;
      const float* fy = weighted ? s.weights.y.ptr() + sy * (std::size_t(j) + std::size_t(ny + 1) * std::size_t(k)) : nullptr;
      const float* wz = weighted ? s.weights.z.ptr() : nullptr;
      for (int i = 0; i < nx; ++i) {
        const std::size_t c = r * sy + std::size_t(i);
        out[i] = 0;
        if (kind[c] != kFluid) continue;
        auto neighbour = [&](std::uint8_t want) {
          return (i > 0 && kind[c - 1] == want) || (i < nx - 1 && kind[c + 1] == want) ||
                 (j > 0 && kind[c - sy] == want) || (j < ny - 1 && kind[c + sy] == want) ||
                 (k > 0 && kind[c - sz] == want) || (k < nz - 1 && kind[c + sz] == want);
        };
        bool seed = neighbour(kSolid);
        if (!seed && !unitRow)
          seed = (i > 0 && kind[c - 1] == kFluid && fx[i] != 1.0f) ||
                 (i < nx - 1 && kind[c + 1] == kFluid && fx[i + 1] != 1.0f) ||
                 (j > 0 && kind[c - sy] == kFluid && fy[i] != 1.0f) ||
                 (j < ny - 1 && kind[c + sy] == kFluid && fy[sy + std::size_t(i)] != 1.0f) ||
                 (k > 0 && kind[c - sz] == kFluid && wz[c] != 1.0f) ||
                 (k < nz - 1 && kind[c + sz] == kFluid && wz[c + sz] != 1.0f);
        out[i] = std::uint8_t(seed);
        count += seed ? 1 : 0;
      }
    }
    return count;
  }, [](std::size_t a, std::size_t b) { return a + b; });
  if (seeds == 0) return;
  // 2. Grown by `radius` (box distance), then the Fluid cells of it as x-runs.
  dilateMaskBox(mask, L.bandScratch, nx, ny, nz, radius);
  for (std::size_t r = 0; r < rows; ++r) {
    const std::uint8_t* m = mask.data() + r * sy;
    std::uint8_t any = 0;
    for (int i = 0; i < nx; ++i) any |= m[i];
    if (!any) continue;
    const std::uint8_t* kr = kind + r * sy;
    const int j = int(r % std::size_t(ny)), k = int(r / std::size_t(ny));
    for (int i = 0; i < nx;) {
      if (!(m[i] && kr[i] == kFluid)) { ++i; continue; }
      int e = i;
      while (e < nx && m[e] && kr[e] == kFluid) ++e;
      L.band.push_back({std::uint32_t(r * sy + std::size_t(i)), std::uint16_t(i), std::uint16_t(e - i), std::uint16_t(j),
                        std::uint16_t(k)});
      i = e;
    }
  }
}

namespace {

/// One colour of the band's red-black Gauss-Seidel on one run: the cells with (i + j + k) & 1 == colour.
/// Weighted: face weights W; else unit weights. Neighbours of the other colour are read, never written.
template <bool Weighted>
inline void bandRunColour(const PoissonSystem& s, int i0, int len, int j, int k, std::size_t c0, int colour,
                          const float* __restrict id, const float* __restrict b, float* __restrict x) {
  const int nx = s.nx, ny = s.ny, nz = s.nz;
  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * std::size_t(ny);
  const bool hasYm = j > 0, hasYp = j < ny - 1, hasZm = k > 0, hasZp = k < nz - 1;
  const std::size_t r = std::size_t(j) + std::size_t(ny) * std::size_t(k);
  const float* wx = Weighted ? s.weights.x.ptr() + r * (sy + 1) : nullptr;                          // x-face (0, j, k)
  const float* wy = Weighted ? s.weights.y.ptr() + sy * (std::size_t(j) + std::size_t(ny + 1) * std::size_t(k)) : nullptr;
  const float* wz = Weighted ? s.weights.z.ptr() + r * sy : nullptr;
  const int first = i0 + (((i0 + j + k) & 1) != colour ? 1 : 0);
  // Non-Fluid entries of x are 0, so every in-domain neighbour is read without a test of its kind.
  for (int i = first; i < i0 + len; i += 2) {
    const std::size_t c = c0 + std::size_t(i - i0);
    float nb = 0.0f;
    if constexpr (Weighted) {
      if (i > 0) nb += wx[i] * x[c - 1];
      if (i < nx - 1) nb += wx[i + 1] * x[c + 1];
      if (hasYm) nb += wy[i] * x[c - sy];
      if (hasYp) nb += wy[sy + std::size_t(i)] * x[c + sy];
      if (hasZm) nb += wz[i] * x[c - sz];
      if (hasZp) nb += wz[sz + std::size_t(i)] * x[c + sz];
    } else {
      if (i > 0) nb += x[c - 1];
      if (i < nx - 1) nb += x[c + 1];
      if (hasYm) nb += x[c - sy];
      if (hasYp) nb += x[c + sy];
      if (hasZm) nb += x[c - sz];
      if (hasZp) nb += x[c + sz];
    }
    x[c] = id[c] * (b[c] + nb);
  }
}

}  // namespace

void MgpcgSolver::Impl::bandSmooth(Level& L, int sweeps, bool forward) {
  // Red-black Gauss-Seidel in place on the band: forward red then black, backward black then red (the
  // A-adjoint: a colour's cells do not touch each other, so each colour's update is A-self-adjoint). Within a
  // colour the updates are independent, so the sweep is parallel and the same at any thread count.
  const PoissonSystem& s = L.sys;
  const float* id = s.invDiag.ptr();
  const float* b = L.b.ptr();
  float* x = L.x.ptr();
  auto colour = [&](int col) {
    parallelBlocks(L.band.size(), 256, [&](std::size_t a, std::size_t e) {
      for (std::size_t q = a; q < e; ++q) {
        const Level::BandRun& R = L.band[q];
        if (s.weighted) bandRunColour<true>(s, R.i0, R.len, R.j, R.k, R.c0, col, id, b, x);
        else bandRunColour<false>(s, R.i0, R.len, R.j, R.k, R.c0, col, id, b, x);
      }
    });
  };
  for (int sweep = 0; sweep < sweeps; ++sweep) {
    colour(forward ? 0 : 1);
    colour(forward ? 1 : 0);
  }
}

void MgpcgSolver::Impl::residual(Level& L) {
  const PoissonSystem& s = L.sys;
  const float* b = L.b.ptr();
  const float* x = L.x.ptr();
  float* t = L.t.ptr();
  const float* d = s.diag.ptr();
  const std::size_t rows = std::size_t(s.ny) * s.nz, grain = poissonRowGrain(s.nx);
  if (s.weighted)
    parallelBlocks(rows, grain, [&](std::size_t r0, std::size_t r1) {
      for (std::size_t r = r0; r < r1; ++r) {
        const StencilRow<float> R = stencilRow(s, x, r);
        const std::size_t o = R.base;
        if (s.rowUnit[r]) { residualRow(s.nx, d + o, b + o, R.c, R.ym, R.yp, R.zm, R.zp, t + o); continue; }
        const FaceRowWeights W = faceRowWeights(s, r);
        residualRowWeighted(s.nx, d + o, b + o, W.x, W.ylo, W.yhi, W.zlo, W.zhi, R.c, R.ym, R.yp, R.zm, R.zp, t + o);
      }
    });
  else
    parallelBlocks(rows, grain, [&](std::size_t r0, std::size_t r1) {
      for (std::size_t r = r0; r < r1; ++r) {
        const StencilRow<float> R = stencilRow(s, x, r);
        const std::size_t o = R.base;
        residualRow(s.nx, d + o, b + o, R.c, R.ym, R.yp, R.zm, R.zp, t + o);
      }
    });
}

void MgpcgSolver::Impl::restrictTo(Level& fine, Level& cl) {
  const int fnx = fine.sys.nx, fny = fine.sys.ny;
  const int cnx = cl.sys.nx, cny = cl.sys.ny, cnz = cl.sys.nz;
  const std::size_t fsy = std::size_t(fnx), fsz = std::size_t(fnx) * fny;
  const float* res = fine.t.ptr();
  float* cb = cl.b.ptr();
  const std::uint8_t* ck = cl.sys.kind.ptr();
  const Restrict1D &rx = fine.rx, &ry = fine.ry, &rz = fine.rz;
  parallelBlocks(std::size_t(cny) * cnz, poissonRowGrain(fnx), [&](std::size_t r0, std::size_t r1) {
    float* line = scratchLine(std::size_t(fnx));
    for (std::size_t r = r0; r < r1; ++r) {
      const int J = int(r % std::size_t(cny)), K = int(r / std::size_t(cny));
      std::fill(line, line + fnx, 0.0f);
      for (int c = 0; c < rz.count[std::size_t(K)]; ++c) {
        const float wz = rz.w[4 * std::size_t(K) + std::size_t(c)];
        const int fk = rz.start[std::size_t(K)] + c;
        for (int b = 0; b < ry.count[std::size_t(J)]; ++b) {
          const float wyz = wz * ry.w[4 * std::size_t(J) + std::size_t(b)];
          if (wyz == 0.0f) continue;
          const int fj = ry.start[std::size_t(J)] + b;
          axpyLine(fnx, wyz, res + std::size_t(fj) * fsy + std::size_t(fk) * fsz, line);
        }
      }
      float* out = cb + r * std::size_t(cnx);
      const std::uint8_t* kk = ck + r * std::size_t(cnx);
      for (int I = 0; I < cnx; ++I) {
        const float* wx = &rx.w[4 * std::size_t(I)];
        const float* src = line + rx.start[std::size_t(I)];
        float acc = 0.0f;
        for (int a = 0; a < rx.count[std::size_t(I)]; ++a) acc += wx[a] * src[a];
        // R = P^T / 2: average (P^T / 8) times 4, the ratio of the unit-spacing operators (2h)^2 / h^2.
        out[I] = kk[I] == kFluid ? 0.5f * acc : 0.0f;
      }
    }
  });
  for (const Level::TransferFix& f : fine.fix)
    if (ck[f.coarse] == kFluid) cb[f.coarse] += 0.5f * f.dw * res[f.fine];
}

void MgpcgSolver::Impl::prolongAdd(Level& cl, Level& fine) {
  const int fnx = fine.sys.nx, fny = fine.sys.ny, fnz = fine.sys.nz;
  const int cnx = cl.sys.nx, cny = cl.sys.ny;
  const std::size_t csy = std::size_t(cnx), csz = std::size_t(cnx) * cny;
  const float* xc = cl.x.ptr();
  float* xf = fine.x.ptr();
  const std::uint8_t* fk = fine.sys.kind.ptr();
  const Prolong1D &px = fine.px, &py = fine.py, &pz = fine.pz;
  parallelBlocks(std::size_t(fny) * fnz, poissonRowGrain(fnx), [&](std::size_t r0, std::size_t r1) {
    float* line = scratchLine(std::size_t(cnx));
    for (std::size_t r = r0; r < r1; ++r) {
      const int j = int(r % std::size_t(fny)), k = int(r / std::size_t(fny));
      const int ys[2] = {py.c0[std::size_t(j)], py.c1[std::size_t(j)]};
      const float wy[2] = {py.w0[std::size_t(j)], py.w1[std::size_t(j)]};
      const int zs[2] = {pz.c0[std::size_t(k)], pz.c1[std::size_t(k)]};
      const float wz[2] = {pz.w0[std::size_t(k)], pz.w1[std::size_t(k)]};
      std::fill(line, line + cnx, 0.0f);
      for (int c = 0; c < 2; ++c)
        for (int b = 0; b < 2; ++b) {
          const float wyz = wy[b] * wz[c];
          if (wyz == 0.0f) continue;
          axpyLine(cnx, wyz, xc + std::size_t(ys[b]) * csy + std::size_t(zs[c]) * csz, line);
        }
      float* out = xf + r * std::size_t(fnx);
      const std::uint8_t* kk = fk + r * std::size_t(fnx);
      // Ends from the tables (they know the side kinds); the interior follows the 3/4, 1/4 pattern.
      auto tableCell = [&](int i) {
        const float v = px.w0[std::size_t(i)] * line[px.c0[std::size_t(i)]] + px.w1[std::size_t(i)] * line[px.c1[std::size_t(i)]];
        if (kk[i] == kFluid) out[i] += v;
      };
      tableCell(0);
      if (fnx > 1) tableCell(fnx - 1);
      const int last = fnx - 2;  // interior fine cells 1 .. fnx-2
      for (int i = 1; i <= last; ++i) {
        const int I = i >> 1;
        const int J = (i & 1) ? I + 1 : I - 1;
        const float v = 0.75f * line[I] + 0.25f * line[J];
        out[i] += kk[i] == kFluid ? v : 0.0f;
      }
    }
  });
  for (const Level::TransferFix& f : fine.fix)
    if (fk[f.fine] == kFluid) xf[f.fine] += f.dw * xc[f.coarse];
}

void MgpcgSolver::Impl::vcycle(std::size_t l) {
  Level& L = levels[l];
  if (l + 1 == levels.size()) { coarseSolve(L); return; }
  // Pre-smoothing S = G_band J^s and post-smoothing its A-adjoint J^s G_band^T (backward Gauss-Seidel is the
  // adjoint of forward), so the V-cycle stays symmetric.
  smooth(L, opt.smoothingSweeps, true);
  if (L.hasBand()) bandSmooth(L, opt.bandSweeps, true);
  residual(L);
  restrictTo(L, levels[l + 1]);
  vcycle(l + 1);
  prolongAdd(levels[l + 1], L);
  if (L.hasBand()) bandSmooth(L, opt.bandSweeps, false);
  smooth(L, opt.smoothingSweeps, false);
}

void MgpcgSolver::Impl::precondition() {
  vcycle(0);
  removeEnclosedMeans(levels[0].sys, levels[0].x.ptr());
}

MgpcgSolver::MgpcgSolver() : impl_(std::make_unique<Impl>()) {}
MgpcgSolver::~MgpcgSolver() = default;

void MgpcgSolver::setOptions(const MgpcgOptions& o) {
  if (o.smoothingSweeps < 1) throw std::invalid_argument("MgpcgOptions: smoothingSweeps must be >= 1");
  if (o.bandSweeps < 0 || o.bandRadius < 0)
    throw std::invalid_argument("MgpcgOptions: bandSweeps and bandRadius must be >= 0");
  impl_->opt = o;
}
const MgpcgOptions& MgpcgSolver::options() const { return impl_->opt; }
const PoissonSystem& MgpcgSolver::system() const { return impl_->levels.at(0).sys; }
int MgpcgSolver::levelCount() const { return int(impl_->levels.size()); }
int MgpcgSolver::coarseFactorizations() const { return impl_->factorizations; }
bool MgpcgSolver::isSetUp() const { return impl_->ready; }

// A ghost-fluid cell's diagonal d exceeds its plain one d0 by the 1/theta of its Air faces, up to 1/thetaMin:
// it is nearly a Dirichlet cell, its value fixed by its own row. Damped Jacobi at the weight w of interior
// cells removes only 1 - w of its error per sweep, and that error times d is the residual the V-cycle
// leaves there. Its weight is raised to omega = 1 - (1 - w) d0 / d (w where d = d0, 1 where d >> d0): the
// smoother stays one diagonal scaling, the same before and after the coarse correction, so the V-cycle stays
// symmetric, and omega <= 1 keeps 2 D / omega - A diagonally dominant. Cells without Air faces keep 1/d.
void MgpcgSolver::Impl::ghostFluidSmoothing() {
  PoissonSystem& s = levels[0].sys;
  if (plainDiag.size() != s.diag.size()) return;
  const float w = opt.jacobiWeight;
  const float* d0 = plainDiag.ptr();
  const float* d = s.diag.ptr();
  float* inv = s.invDiag.ptr();
  parallelBlocks(s.diag.size(), kVectorBlock, [&](std::size_t a, std::size_t e) {
    for (std::size_t c = a; c < e; ++c)
      if (d[c] != d0[c] && d[c] > 0.0f) inv[c] = (1.0f - (1.0f - w) * d0[c] / d[c]) / (w * d[c]);
  });
}

void MgpcgSolver::updateGhostFluid(const Array3f& liquidPhi, float thetaMin) {
  Impl& m = *impl_;
  if (!m.ready) throw std::logic_error("MgpcgSolver::updateGhostFluid before setup");
  applyGhostFluid(m.levels[0].sys, liquidPhi, thetaMin);
  m.ghostFluidSmoothing();
  if (m.levels.size() == 1) { m.factorValid = false; m.buildCoarseSolver(); }
}

void MgpcgSolver::setup(const Array3u8& kind, const DomainBoundary& boundary, const MgpcgOptions& options,
                        const Array3f* liquidPhi, float thetaMin, const FaceWeights* weights) {
  setOptions(options);
  Impl& m = *impl_;
  m.ready = false;
  m.lowRank.clear();
  m.coupled.clear();
  m.coupledPinv.clear();
  m.coupledNull.clear();
  // Levels are rebuilt in place: for an unchanged grid shape their buffers keep their allocations (a new
  // cell-kind pattern, e.g. a moving solid, then costs no fresh pages).
  std::size_t count = 0;
  auto nextLevel = [&]() -> Impl::Level& {
    if (m.levels.size() <= count) m.levels.emplace_back();
    return m.levels[count++];
  };
  buildPoissonSystem(kind, boundary, nextLevel().sys, 1.0f, weights);
  const bool weighted = m.levels[0].sys.weighted;
  // Solid cells close their faces for the coarsening and the transfers (closedFaceTransfers): the coarse
  // levels are then weighted too.
  const bool solids = m.opt.closedFaceTransfers && m.buildSolidClosedWeights();
  const bool coarseWeighted = weighted || solids;
  if (liquidPhi) {
    m.plainDiag = m.levels[0].sys.diag;
    applyGhostFluid(m.levels[0].sys, *liquidPhi, thetaMin);
    m.ghostFluidSmoothing();
  } else {
    m.plainDiag.data.clear();
    m.plainDiag.nx = m.plainDiag.ny = m.plainDiag.nz = 0;
  }
  // Coarsen while the level is large and every axis can halve (McAdams et al. 2010, section 3).
  while (true) {
    const PoissonSystem& f = m.levels[count - 1].sys;
    if (f.cellCount() <= std::size_t(std::max(1, m.opt.coarsestMaxCells))) break;
    if (f.nx < 2 || f.ny < 2 || f.nz < 2) break;
    const int cx = (f.nx + 1) / 2, cy = (f.ny + 1) / 2, cz = (f.nz + 1) / 2;
    if (m.coarseKinds.size() < count) m.coarseKinds.resize(count);
    Array3u8& ck = m.coarseKinds[count - 1];
    if (!(ck.nx == cx && ck.ny == cy && ck.nz == cz && ck.size() == std::size_t(cx) * cy * cz)) ck.resize(cx, cy, cz, kSolid);
    // Coarse kinds, parallel over coarse rows: each of the (up to) four fine rows under a coarse row ORs
    // the kind bits (1 << kind) of its x-pairs into a line of masks, which then decides Air > Fluid > Solid.
    const int fnx = f.nx, fny = f.ny, fnz = f.nz;
    const std::uint8_t* fk = f.kind.ptr();
    std::uint8_t* ckp = ck.ptr();
    const int pairs = fnx / 2;  // full x-pairs; an odd last fine cell forms a pair alone
    parallelBlocks(std::size_t(cy) * cz, poissonRowGrain(f.nx) / 2 + 1, [&](std::size_t r0, std::size_t r1) {
      std::uint8_t* mask = scratchMask(std::size_t(cx));
      for (std::size_t r = r0; r < r1; ++r) {
        const int J = int(r % std::size_t(cy)), K = int(r / std::size_t(cy));
        const int b1 = std::min(2 * J + 2, fny), c1 = std::min(2 * K + 2, fnz);
        std::fill(mask, mask + cx, std::uint8_t(0));
        for (int c = 2 * K; c < c1; ++c)
          for (int b = 2 * J; b < b1; ++b) {
            const std::uint8_t* row = fk + std::size_t(fnx) * (std::size_t(b) + std::size_t(fny) * std::size_t(c));
            for (int I = 0; I < pairs; ++I)
              mask[I] |= std::uint8_t((1u << row[2 * I]) | (1u << row[2 * I + 1]));
            if (fnx & 1) mask[cx - 1] |= std::uint8_t(1u << row[fnx - 1]);
          }
        // A coarse cell on the far side of an odd axis covers one fine cell; beyond an Open side its
        // missing half is the Dirichlet air, so it is Air, as a cell half in air is (and as padding the
        // grid with air cells beyond the side would make it).
        const bool partialRow = (boundary[3] == BoundaryKind::Open && 2 * J + 1 == fny) ||
                                (boundary[5] == BoundaryKind::Open && 2 * K + 1 == fnz);
        if (partialRow) std::fill(mask, mask + cx, std::uint8_t(1u << kAir));
        else if ((fnx & 1) && boundary[1] == BoundaryKind::Open) mask[cx - 1] |= std::uint8_t(1u << kAir);
        std::uint8_t* out = ckp + r * std::size_t(cx);
        for (int I = 0; I < cx; ++I)
          out[I] = (mask[I] & (1u << kAir)) ? kAir : ((mask[I] & (1u << kFluid)) ? kFluid : kSolid);
      }
    });
    Impl::Level& fl = m.levels[count - 1];
    buildTransfer1D(fl.sys.nx, cx, boundary[0] == BoundaryKind::Open, boundary[1] == BoundaryKind::Open, fl.px, fl.rx);
    buildTransfer1D(fl.sys.ny, cy, boundary[2] == BoundaryKind::Open, boundary[3] == BoundaryKind::Open, fl.py, fl.ry);
    buildTransfer1D(fl.sys.nz, cz, boundary[4] == BoundaryKind::Open, boundary[5] == BoundaryKind::Open, fl.pz, fl.rz);
    // Open-side ghost weight h_l / (h_l/2 + h_0/2): the Dirichlet value stays h_0/2 beyond the face.
    const double ratio = double(1u << count);
    Impl::Level& next = nextLevel();  // (may reallocate m.levels: fl is not used below)
    if (coarseWeighted) {
      // Coarsened weights, written in place into the coarse system (buildPoissonSystem then copies nothing).
      const PoissonSystem& fs = m.levels[count - 2].sys;
      const FaceWeights& fw = (count == 2 && solids) ? m.solidClosed : fs.weights;
      coarsenFaceWeights(fw, fs.nx, fs.ny, fs.nz, cx, cy, cz, m.opt.closedFaceTransfers, next.sys.weights);
    }
    buildPoissonSystem(ck, boundary, next.sys, float(1.0 / (0.5 + 0.5 / ratio)), coarseWeighted ? &next.sys.weights : nullptr);
  }
  m.levels.resize(count);
  for (std::size_t l = 0; l < m.levels.size(); ++l) {
    Impl::Level& L = m.levels[l];
    if (l + 1 < m.levels.size() && m.opt.bandSweeps > 0) m.buildBand(L, m.opt.bandRadius);
    else L.band.clear();
    if (l + 1 < m.levels.size()) m.buildTransferFix(L, m.levels[l + 1], l == 0 && solids ? &m.solidClosed : nullptr);
    else L.fix.clear();
  }
  // Level vectors and the CG vectors: every kernel writes them in full before reading them (the V-cycle
  // starts each level from x = w D^-1 b, b comes from restriction or from r, r / p / q are set at the start
  // of solve()), so for an unchanged shape they are kept as they are instead of being refilled.
  auto ensure = [](auto& a, int nx, int ny, int nz) {
    if (!(a.nx == nx && a.ny == ny && a.nz == nz && a.size() == std::size_t(nx) * ny * nz)) a.resize(nx, ny, nz, 0);
  };
  for (auto& L : m.levels) {
    ensure(L.x, L.sys.nx, L.sys.ny, L.sys.nz);
    ensure(L.b, L.sys.nx, L.sys.ny, L.sys.nz);
    ensure(L.t, L.sys.nx, L.sys.ny, L.sys.nz);
  }
  m.updateCoarseSolver();
  const PoissonSystem& s = m.levels[0].sys;
  ensure(m.r, s.nx, s.ny, s.nz);
  ensure(m.p, s.nx, s.ny, s.nz);
  ensure(m.q, s.nx, s.ny, s.nz);
  const std::size_t partialCount = s.cellCount() / kVectorBlock + std::size_t(s.ny) * s.nz + 2;
  if (m.partials.size() < partialCount) m.partials.assign(partialCount, 0.0);
  m.ready = true;
}

void MgpcgSolver::applyPreconditioner(const Array3d& r, Array3d& z) {
  Impl& m = *impl_;
  if (!m.ready) throw std::logic_error("MgpcgSolver::applyPreconditioner before setup");
  Impl::Level& L0 = m.levels[0];
  for (std::size_t c = 0; c < L0.sys.cellCount(); ++c) L0.b.data[c] = L0.sys.isFluid(c) ? float(r.data[c]) : 0.0f;
  m.precondition();
  z.resize(L0.sys.nx, L0.sys.ny, L0.sys.nz);
  for (std::size_t c = 0; c < L0.sys.cellCount(); ++c) z.data[c] = double(L0.x.data[c]);
}

void MgpcgSolver::setLowRank(std::vector<LowRankTerm> terms) {
  Impl& m = *impl_;
  if (!m.ready) throw std::logic_error("MgpcgSolver::setLowRank before setup");
  const std::uint8_t* kind = m.levels[0].sys.kind.ptr();
  const std::size_t n = m.levels[0].sys.cellCount();
  for (LowRankTerm& t : terms) {
    std::size_t k = 0;
    for (std::size_t c = 0; c < t.cells.size(); ++c) {
      if (t.cells[c] >= n) throw std::invalid_argument("MgpcgSolver::setLowRank: a cell outside the grid");
      if (kind[t.cells[c]] != kFluid) continue;
      t.cells[k] = t.cells[c];
      t.J[k++] = t.J[c];
    }
    t.cells.resize(k);
    t.J.resize(k);
  }
  m.lowRank = std::move(terms);
  setLowRankComponents();
}

namespace {

// Sum of v over enclosed component c of s (deterministic: runs in order).
template <class T>
double componentSum(const PoissonSystem& s, int c, const T* v) {
  double acc = 0.0;
  for (std::size_t r = s.enclosedOffsets[std::size_t(c)]; r < s.enclosedOffsets[std::size_t(c) + 1]; ++r) {
    const CellRun& run = s.enclosedRuns[r];
    for (std::uint32_t i = 0; i < run.length; ++i) acc += double(v[run.begin + i]);
  }
  return acc;
}

template <class T>
void componentAdd(const PoissonSystem& s, int c, T* v, double value) {
  for (std::size_t r = s.enclosedOffsets[std::size_t(c)]; r < s.enclosedOffsets[std::size_t(c) + 1]; ++r) {
    const CellRun& run = s.enclosedRuns[r];
    for (std::uint32_t i = 0; i < run.length; ++i) v[run.begin + i] += T(value);
  }
}

}  // namespace

void MgpcgSolver::setLowRankComponents() {
  Impl& m = *impl_;
  m.coupled.clear();
  m.coupledPinv.clear();
  m.coupledNull.clear();
  const PoissonSystem& s = m.levels[0].sys;
  if (m.lowRank.empty() || s.enclosedComponentCount() == 0) return;
  // a[t][c] = J_t e_c for the components each term reaches.
  std::vector<std::vector<std::pair<int, std::array<double, 6>>>> a(m.lowRank.size());
  std::vector<std::uint8_t> reached(std::size_t(s.enclosedComponentCount()), 0);
  std::vector<int> enclosedOf(std::size_t(s.enclosedComponentCount()), -1);
  // Each cell's enclosed component, from the components' runs (a buffer kept between setups).
  std::vector<std::int32_t>& cellEnclosed = m.cellEnclosed;
  cellEnclosed.assign(s.cellCount(), -1);
  for (int c = 0; c < s.enclosedComponentCount(); ++c)
    for (std::size_t r = s.enclosedOffsets[std::size_t(c)]; r < s.enclosedOffsets[std::size_t(c) + 1]; ++r)
      for (std::uint32_t i = 0; i < s.enclosedRuns[r].length; ++i) cellEnclosed[s.enclosedRuns[r].begin + i] = c;
  for (std::size_t t = 0; t < m.lowRank.size(); ++t) {
    const LowRankTerm& T = m.lowRank[t];
    for (std::size_t k = 0; k < T.cells.size(); ++k) {
      const int c = cellEnclosed[T.cells[k]];
      if (c < 0) continue;
      auto it = std::find_if(a[t].begin(), a[t].end(), [c](const auto& p) { return p.first == c; });
      if (it == a[t].end()) {
        a[t].push_back({c, {0, 0, 0, 0, 0, 0}});
        it = a[t].end() - 1;
      }
      for (int d = 0; d < 6; ++d) it->second[std::size_t(d)] += T.J[k][std::size_t(d)];
      reached[std::size_t(c)] = 1;
    }
  }
  for (int c = 0; c < s.enclosedComponentCount(); ++c)
    if (reached[std::size_t(c)]) {
      enclosedOf[std::size_t(c)] = int(m.coupled.size());
      m.coupled.push_back(c);
    }
  const int n = int(m.coupled.size());
  if (n == 0) return;
  Eigen::MatrixXd G = Eigen::MatrixXd::Zero(n, n);
  for (std::size_t t = 0; t < m.lowRank.size(); ++t)
    for (const auto& [c, ac] : a[t])
      for (const auto& [d, ad] : a[t]) {
        double v = 0.0;
        for (int i = 0; i < 6; ++i)
          for (int j = 0; j < 6; ++j) v += ac[std::size_t(i)] * m.lowRank[t].C[std::size_t(6 * i + j)] * ad[std::size_t(j)];
        G(enclosedOf[std::size_t(c)], enclosedOf[std::size_t(d)]) += v;
      }
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(G);
  const double top = std::max(eig.eigenvalues().cwiseAbs().maxCoeff(), 1e-300);
  Eigen::MatrixXd pinv = Eigen::MatrixXd::Zero(n, n);
  std::vector<Eigen::VectorXd> nulls;
  for (int k = 0; k < n; ++k) {
    const double lambda = eig.eigenvalues()[k];
    const Eigen::VectorXd q = eig.eigenvectors().col(k);
    if (lambda > 1e-10 * top) pinv += q * q.transpose() / lambda;
    else nulls.push_back(q);
  }
  m.coupledPinv.assign(std::size_t(n) * std::size_t(n), 0.0);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) m.coupledPinv[std::size_t(i * n + j)] = pinv(i, j);
  // Gram-Schmidt of the null combinations in the cell inner product (e_c . e_d = count_c delta_cd).
  for (const Eigen::VectorXd& q : nulls) {
    std::vector<double> u(q.data(), q.data() + n);
    for (const std::vector<double>& b : m.coupledNull) {
      double ub = 0, bb = 0;
      for (int i = 0; i < n; ++i) {
        const double w = double(s.enclosedCellCounts[std::size_t(m.coupled[std::size_t(i)])]);
        ub += u[std::size_t(i)] * b[std::size_t(i)] * w;
        bb += b[std::size_t(i)] * b[std::size_t(i)] * w;
      }
      for (int i = 0; i < n; ++i) u[std::size_t(i)] -= ub / bb * b[std::size_t(i)];
    }
    m.coupledNull.push_back(std::move(u));
  }
}

namespace {

// y += J^T C J x over the terms; returns x . (J^T C J x). Serial and in a fixed order (the terms' supports
// are a body's surface cells, small beside the grid): the same sums at any thread count.
double applyLowRank(const std::vector<LowRankTerm>& terms, const double* x, double* y) {
  double xy = 0.0;
  for (const LowRankTerm& t : terms) {
    double a[6] = {0, 0, 0, 0, 0, 0};
    for (std::size_t c = 0; c < t.cells.size(); ++c)
      for (int d = 0; d < 6; ++d) a[d] += t.J[c][std::size_t(d)] * x[t.cells[c]];
    double ca[6];
    for (int d = 0; d < 6; ++d) {
      ca[d] = 0.0;
      for (int e = 0; e < 6; ++e) ca[d] += t.C[std::size_t(6 * d + e)] * a[e];
      xy += a[d] * ca[d];
    }
    for (std::size_t c = 0; c < t.cells.size(); ++c) {
      double s = 0.0;
      for (int d = 0; d < 6; ++d) s += t.J[c][std::size_t(d)] * ca[d];
      y[t.cells[c]] += s;
    }
  }
  return xy;
}

}  // namespace

MgpcgStats MgpcgSolver::solve(const Array3d& bIn, Array3d& xOut) {
  Impl& m = *impl_;
  if (!m.ready) throw std::logic_error("MgpcgSolver::solve before setup");
  Impl::Level& L0 = m.levels[0];
  const PoissonSystem& s = L0.sys;
  const std::size_t n = s.cellCount(), rows = std::size_t(s.ny) * s.nz, rowGrain = poissonRowGrain(s.nx);
  if (bIn.nx != s.nx || bIn.ny != s.ny || bIn.nz != s.nz) throw std::invalid_argument("MgpcgSolver::solve: b has the wrong shape");
  if (!(xOut.nx == s.nx && xOut.ny == s.ny && xOut.nz == s.nz && xOut.size() == n)) xOut.resize(s.nx, s.ny, s.nz, 0.0);
  double* __restrict x = xOut.ptr();
  double* __restrict r = m.r.ptr();
  double* __restrict p = m.p.ptr();
  double* __restrict q = m.q.ptr();
  const double* b = bIn.ptr();
  const std::uint8_t* kind = s.kind.ptr();
  float* __restrict z = nullptr;  // levels[0].x after precondition (its buffer swaps inside smoothing)
  MgpcgStats st;

  // r = b (Fluid cells only), x = 0, made compatible on enclosed components.
  parallelBlocks(n, kVectorBlock, [&](std::size_t a, std::size_t e) {
    for (std::size_t c = a; c < e; ++c) { r[c] = kind[c] == kFluid ? b[c] : 0.0; x[c] = 0.0; }
  });
  // The range of the operator: zero mean on every enclosed component the low-rank terms do not reach; on
  // those they reach, orthogonal to the combinations still in the null space.
  const int nc = int(m.coupled.size());
  std::vector<double> sums(static_cast<std::size_t>(nc), 0.0), pinvR(static_cast<std::size_t>(nc), 0.0);
  auto compatible = [&](double* v) {
    for (int i = 0; i < nc; ++i) sums[std::size_t(i)] = componentSum(s, m.coupled[std::size_t(i)], v);
    removeEnclosedMeans(s, v);
    for (int i = 0; i < nc; ++i) {
      const int c = m.coupled[std::size_t(i)];
      componentAdd(s, c, v, sums[std::size_t(i)] / double(s.enclosedCellCounts[std::size_t(c)]));
    }
    for (const std::vector<double>& u : m.coupledNull) {
      double uv = 0, uu = 0;
      for (int i = 0; i < nc; ++i) {
        uv += u[std::size_t(i)] * componentSum(s, m.coupled[std::size_t(i)], v);
        uu += u[std::size_t(i)] * u[std::size_t(i)] * double(s.enclosedCellCounts[std::size_t(m.coupled[std::size_t(i)])]);
      }
      for (int i = 0; i < nc; ++i) componentAdd(s, m.coupled[std::size_t(i)], v, -uv / uu * u[std::size_t(i)]);
    }
  };
  compatible(r);
  auto dot = [&](const double* u, const double* v) {
    return m.blockSum(n, kVectorBlock, [&](std::size_t a, std::size_t e) {
      double s0 = 0, s1 = 0, s2 = 0, s3 = 0;
      std::size_t c = a;
      for (; c + 4 <= e; c += 4) { s0 += u[c] * v[c]; s1 += u[c + 1] * v[c + 1]; s2 += u[c + 2] * v[c + 2]; s3 += u[c + 3] * v[c + 3]; }
      for (; c < e; ++c) s0 += u[c] * v[c];
      return (s0 + s1) + (s2 + s3);
    });
  };
  const double bb = dot(r, r);
  if (!std::isfinite(bb)) { st.finite = false; st.relativeResidual = bb; return st; }
  if (bb == 0.0) { st.converged = true; return st; }
  const double bnorm = std::sqrt(bb);

  // z = M r (float); restart() also sets p = z and returns r.z.
  auto applyM = [&]() {  // levels[0].b must hold float(r)
    m.precondition();
    z = L0.x.ptr();
    // The V-cycle leaves the enclosed components' constants out; on those the terms reach, the exact
    // inverse of the operator there: z += E G^+ E^T r (symmetric, so CG stays valid).
    if (nc > 0) {
      for (int i = 0; i < nc; ++i) sums[std::size_t(i)] = componentSum(s, m.coupled[std::size_t(i)], static_cast<const double*>(r));
      for (int i = 0; i < nc; ++i) {
        double acc = 0;
        for (int j = 0; j < nc; ++j) acc += m.coupledPinv[std::size_t(i * nc + j)] * sums[std::size_t(j)];
        pinvR[std::size_t(i)] = acc;
      }
      for (int i = 0; i < nc; ++i) componentAdd(s, m.coupled[std::size_t(i)], z, pinvR[std::size_t(i)]);
    }
  };
  auto restart = [&]() -> double {
    float* lb = L0.b.ptr();
    parallelBlocks(n, kVectorBlock, [&](std::size_t a, std::size_t e) {
      for (std::size_t c = a; c < e; ++c) lb[c] = float(r[c]);
    });
    applyM();
    return m.blockSum(n, kVectorBlock, [&](std::size_t a, std::size_t e) {
      double s0 = 0;
      for (std::size_t c = a; c < e; ++c) { p[c] = double(z[c]); s0 += r[c] * p[c]; }
      return s0;
    });
  };
  double rho = restart();
  double relRes = 1.0;
  int it = 0;
  while (it < m.opt.maxIterations) {
    ++it;
    // q = A p and p.q, row by row (the row is still in cache for the dot).
    const double pqGrid = m.blockSum(rows, rowGrain, [&](std::size_t r0, std::size_t r1) {
      double acc[4] = {0, 0, 0, 0};
      for (std::size_t r = r0; r < r1; ++r) {
        const StencilRow<double> R = stencilRow(s, static_cast<const double*>(p), r);
        poissonApplyRowOf(s, R, r, static_cast<double*>(q));
        const double* pr = R.c;
        const double* qr = q + R.base;
        int i = 0;
        for (; i + 4 <= s.nx; i += 4)
          for (int l = 0; l < 4; ++l) acc[l] += pr[i + l] * qr[i + l];
        for (; i < s.nx; ++i) acc[0] += pr[i] * qr[i];
      }
      return (acc[0] + acc[1]) + (acc[2] + acc[3]);
    });
    const double pq = pqGrid + applyLowRank(m.lowRank, p, q);
    if (!std::isfinite(pq) || !std::isfinite(rho)) { st.finite = false; break; }
    if (pq <= 0.0) break;  // p = 0 in the A-norm: nothing left to reduce
    const double alpha = rho / pq;
    // x += alpha p, r -= alpha q, r.r, and r in float as the V-cycle's right-hand side (one pass).
    float* __restrict lb = L0.b.ptr();
    const double rr = m.blockSum(n, kVectorBlock, [&](std::size_t a, std::size_t e) {
      double s0 = 0, s1 = 0;
      std::size_t c = a;
      for (; c + 2 <= e; c += 2) {
        x[c] += alpha * p[c]; r[c] -= alpha * q[c]; s0 += r[c] * r[c]; lb[c] = float(r[c]);
        x[c + 1] += alpha * p[c + 1]; r[c + 1] -= alpha * q[c + 1]; s1 += r[c + 1] * r[c + 1]; lb[c + 1] = float(r[c + 1]);
      }
      for (; c < e; ++c) { x[c] += alpha * p[c]; r[c] -= alpha * q[c]; s0 += r[c] * r[c]; lb[c] = float(r[c]); }
      return s0 + s1;
    });
    if (!std::isfinite(rr)) { st.finite = false; break; }
    relRes = std::sqrt(rr) / bnorm;
    if (relRes <= m.opt.tolerance) {
      // Check the true residual (the recursive one drifts); continue from it if it is not yet small enough.
      applyPoisson(s, static_cast<const double*>(x), q);
      applyLowRank(m.lowRank, x, q);
      parallelBlocks(n, kVectorBlock, [&](std::size_t a, std::size_t e) {
        for (std::size_t c = a; c < e; ++c) r[c] = (kind[c] == kFluid ? b[c] : 0.0) - q[c];
      });
      compatible(r);  // b's projection, applied to b - A x (A x is in the range)
      relRes = std::sqrt(dot(r, r)) / bnorm;
      if (relRes <= m.opt.tolerance) { st.converged = true; break; }
      rho = restart();
      continue;
    }
    applyM();
    // Polak-Ribiere beta = z.(r_new - r_old) / rho = -alpha z.q / rho; rho_new = r.z.
    double rz = 0.0, zq = 0.0;
    m.blockSum2(n, kVectorBlock, rz, zq, [&](std::size_t a, std::size_t e, double& s0, double& s1) {
      double t0 = 0, t1 = 0;
      for (std::size_t c = a; c < e; ++c) { const double zc = double(z[c]); t0 += r[c] * zc; t1 += zc * q[c]; }
      s0 = t0; s1 = t1;
    });
    const double beta = -alpha * zq / rho;
    rho = rz;
    if (!std::isfinite(beta)) { st.finite = false; break; }
    parallelBlocks(n, kVectorBlock, [&](std::size_t a, std::size_t e) {
      for (std::size_t c = a; c < e; ++c) p[c] = double(z[c]) + beta * p[c];
    });
  }
  st.iterations = it;
  st.relativeResidual = relRes;
  if (st.finite && !st.converged) {
    // Report the true residual also when the iteration limit stopped us.
    applyPoisson(s, static_cast<const double*>(x), q);
    applyLowRank(m.lowRank, x, q);
    parallelBlocks(n, kVectorBlock, [&](std::size_t a, std::size_t e) {
      for (std::size_t c = a; c < e; ++c) r[c] = (kind[c] == kFluid ? b[c] : 0.0) - q[c];
    });
    compatible(r);
    st.relativeResidual = std::sqrt(dot(r, r)) / bnorm;
    st.finite = std::isfinite(st.relativeResidual);
  }
  return st;
}

}  // namespace mb
