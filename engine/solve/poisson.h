#pragma once
/// \file
/// The 7-point pressure Poisson operator on a uniform cell-centred grid, in unit spacing and SPD form:
///   (A p)_c = sum over the 6 neighbours n of c that are neither Solid nor a Wall ghost of (p_c - p_n),
/// with p_n = 0 for Air cells and Open ghosts (Dirichlet), unknowns only at Fluid cells (Bridson's
/// "Fluid Simulation for Computer Graphics", ch. 5; the paper's eq. 3 with the boundary conditions of its
/// section VIII). Every vector this operator touches keeps its non-Fluid entries at 0: that is what lets the
/// kernel read Solid and Air neighbours without branching (they contribute 0), while the diagonal carries
/// the difference between them (Air counts, Solid does not).
///
/// Free surface (ghost fluid, Gibou, Fedkiw, Cheng, Kang 2002, as used by Enright, Marschner, Fedkiw 2002):
/// with a liquid level set phi (cell-centred, phi < 0 liquid), p = 0 sits at the sub-cell zero of phi on
/// each Fluid-Air edge, theta dx from the Fluid centre, theta = phi_c / (phi_c - phi_air) in (0, 1]. The
/// one-sided difference (0 - p_c) / (theta dx) makes that face's diagonal term 1/theta instead of 1 and
/// leaves the off-diagonals alone (the Air neighbour carries no unknown), so applyGhostFluid() only rewrites
/// `diag` and `invDiag` of the Fluid cells that touch Air: every kernel below is unchanged and A stays SPD.
///
/// Per-face coefficients (FaceWeights, optional): (A p)_c = sum over the faces f of c of w_f (p_c - p_n) with
/// the same neighbour rules, a face of weight 0 closed like a Solid neighbour (Neumann). This is the
/// variable-density operator div (grad p / rho) of two-way solid-fluid coupling (the paper's section VIII
/// after Guendelman, Selle, Losasso, Fedkiw 2005: w_f = rho_ref / rho_f, the face density the fluid's or the
/// solid's), and it closes the MAC faces a thin shell crosses without filling a cell. A stays symmetric
/// (A_cn = -w_f both ways) and diagonally dominant, so SPD on every component that reaches a Dirichlet value
/// through faces of positive weight. Without weights the unit kernels below run unchanged.
///
/// Singular pieces: a connected component of Fluid cells with no Air neighbour and no Open ghost (an
/// "enclosed" component) has the constant vector in the null space. Such components are recorded as lists
/// of x-runs; removeEnclosedMeans() projects a vector onto mean zero on each of them, which is what the
/// solvers do to the right-hand side (making it compatible) and to their iterates/preconditioned vectors.
#include "engine/grid/array3.h"
#include "engine/grid/grid.h"

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace mb {

/// A run of consecutive cells [begin, begin + length) in linear (x fastest) index order.
struct CellRun {
  std::size_t begin = 0;
  std::uint32_t length = 0;
};

/// Scratch of buildPoissonSystem() (the run-based component labelling), kept with the system so that a new
/// cell-kind pattern on the same grid allocates nothing. Runs are maximal x-runs of Fluid cells in linear
/// order; rowRunStart[r] .. rowRunStart[r+1] are the runs of row r = j + ny k.
struct PoissonSetupWorkspace {
  std::vector<std::size_t> rowRunStart;
  std::vector<int> runX0, runX1;          ///< x range [x0, x1) of each run
  std::vector<std::uint8_t> runDir;       ///< run touches Air or an Open side
  std::vector<std::uint32_t> parent;      ///< union-find over runs
  std::vector<std::int32_t> runComponent;
  std::vector<std::uint8_t> componentOpen;
  std::vector<std::int32_t> compIndex;
  std::vector<std::size_t> cursor;
  /// Weighted systems: per row r, bit 0 set if every y-face between rows r - 1 and r has weight > 0, bit 1
  /// the same for the z-faces between rows r - ny and r (then the run join needs no face scan).
  std::vector<std::uint8_t> rowFacesOpen;
};

/// Per-face coefficients of the operator on the MAC face layouts (components/mac_velocity.h): x is
/// (nx+1,ny,nz), y (nx,ny+1,nz), z (nx,ny,nz+1). Weights are finite and >= 0; 0 closes the face. An empty
/// struct (all three arrays empty) means every weight is 1.
struct FaceWeights {
  Array3f x, y, z;
  bool empty() const { return x.size() == 0 && y.size() == 0 && z.size() == 0; }
};

/// One grid level of the Poisson problem: cell kinds, the diagonal and the enclosed components.
struct PoissonSystem {
  int nx = 0, ny = 0, nz = 0;
  DomainBoundary boundary{};
  Array3u8 kind;  ///< CellKind per cell
  Array3f diag;   ///< A's diagonal: sum of the weights of the faces to neighbours that are neither Solid nor a
                  ///< Wall ghost (their number without weights); 0 off Fluid
  Array3f invDiag;  ///< 1/diag where diag > 0, else 0 (smoothers)
  std::size_t fluidCount = 0;  ///< number of unknowns
  /// Enclosed components: runs of component c are enclosedRuns[enclosedOffsets[c] .. enclosedOffsets[c+1]).
  std::vector<CellRun> enclosedRuns;
  std::vector<std::size_t> enclosedOffsets;     ///< size = components + 1 (or empty)
  std::vector<std::size_t> enclosedCellCounts;  ///< cells per enclosed component
  std::vector<std::int32_t> component;  ///< per cell: connected-component id of Fluid cells, -1 elsewhere
  std::vector<double> zeroRow;  ///< nx zeros: stands in for the row beyond the domain in the kernels
  float openGhostWeight = 1.0f;  ///< diagonal weight of an Open-side ghost (see buildPoissonSystem)
  bool ghostFluid = false;       ///< true once applyGhostFluid() has set sub-cell Air weights
  bool weighted = false;         ///< true: the off-diagonals are -weights (else -1, and weights is empty)
  FaceWeights weights;           ///< the face weights when weighted
  /// Per row (j + ny k) of a weighted system: 1 when every face of the row's cells has weight 1. Those rows
  /// run the unit kernels (the same bits, as the weighted kernels do the same operations with unit weights),
  /// which read no weights: a sheet or a body touches a few rows of a large grid.
  std::vector<std::uint8_t> rowUnit;
  PoissonSetupWorkspace setupWork;  ///< buildPoissonSystem's scratch (reused for a new pattern)

  std::size_t cellCount() const { return std::size_t(nx) * ny * nz; }
  int enclosedComponentCount() const { return int(enclosedCellCounts.size()); }
  bool isFluid(std::size_t idx) const { return kind.data[idx] == std::uint8_t(CellKind::Fluid); }
};

/// Builds the operator for cell kinds `kind` (nx,ny,nz) and the domain sides `boundary`: diagonal, inverse
/// diagonal, enclosed components (6-connected Fluid cells; a component is open if any cell touches Air or an
/// Open side). Done once per cell-kind pattern, which for a liquid is every substep, so it is cheap: two
/// parallel passes over the rows (diagonal and x-runs of Fluid cells) and a union-find over the runs
/// (O(runs), about one per row) instead of a flood fill over cells; for an unchanged grid shape nothing is
/// allocated. The component ids are those of a flood fill started from cells in linear order.
/// `openGhostWeight` is the coefficient of an Open-side ghost in the diagonal: 1 on the finest grid (p = 0 at
/// the ghost cell centre, h/2 beyond the face). Coarse multigrid levels pass h_l / (h_l/2 + h_0/2) so that
/// every level puts the Dirichlet value at the same place.
/// `weights` (optional, may point at out.weights: then nothing is copied): per-face coefficients; a face of
/// weight 0 is closed for the diagonal and for the component search (a closed sheet of them splits a region
/// into separate components). Null or empty: unit weights, the unit kernels. Throws std::invalid_argument for
/// a wrong shape or a negative / non-finite weight (naming the axis and the face).
void buildPoissonSystem(const Array3u8& kind, const DomainBoundary& boundary, PoissonSystem& out,
                        float openGhostWeight = 1.0f, const FaceWeights* weights = nullptr);

/// Throws std::invalid_argument unless w has the face layouts of an (nx,ny,nz) grid and every weight is
/// finite and >= 0; the message starts with `who` and names the axis and the first bad face in linear order.
void validateFaceWeights(const FaceWeights& w, int nx, int ny, int nz, const char* who);

/// Smallest theta the ghost fluid uses (per cell: ghostFluidCellPhi). Clamping lifts a cell's surface by at
/// most 1e-4 dx (a pressure error of ~1e-4 of one cell's hydrostatic step), while an unclamped 1/theta grows
/// without bound as the interface reaches a Fluid centre (phi_c -> 0), and with it the diagonal and the
/// condition number; the V-cycle runs in float. The lifted cell is a bump of thetaMin dx beside its
/// neighbours, which moves a pool whose surface lies on a row of centres by ~5 thetaMin g dt per substep:
/// 2.2e-3 m/s (16 cells, dt 1/48) at 1e-3, 2.5e-4 m/s at 1e-4 (Liquid.AStillPoolWhoseSurfaceLiesOnARowOf
/// CellCentresStaysStill; the target is 1e-3 sqrt(g h)). A diagonal of 1e4 would cost MGPCG iterations
/// (14 instead of 8 for a surface 1e-6 dx above a row of centres) if those cells were damped like interior
/// ones; the V-cycle relaxes them nearly exactly instead (MgpcgSolver, ghostFluidSmoothing): 7 iterations
/// there (tests/solve/mgpcg_test.cpp), and dam_break.json's mean falls from 11.0 to 10.5 (2026-12-24).
constexpr float kGhostFluidThetaMin = 1e-4f;

/// The ghost-fluid weight 1/theta of the face between a Fluid cell (level-set value phiFluid < 0) and an Air
/// neighbour (phiAir >= 0): theta = phiFluid / (phiFluid - phiAir), clamped to [thetaMin, 1]. A pair whose
/// signs do not bracket the interface (cell kinds given independently of phi) falls back to theta = 1, the
/// Dirichlet value at the Air cell's centre. The same float is used by the operator and by the projection's
/// face gradient, so the two are discretely consistent.
inline float ghostFluidWeight(float phiFluid, float phiAir, float thetaMin = kGhostFluidThetaMin) {
  if (!(phiFluid < 0.0f) || !(phiAir >= 0.0f)) return 1.0f;
  const double theta = double(phiFluid) / (double(phiFluid) - double(phiAir));
  return float(1.0 / std::clamp(theta, double(thetaMin), 1.0));
}

/// The value of phi the ghost fluid reads at Fluid cell c (linear index into an nx x ny x nz grid of kinds
/// and phi): phi_c itself, unless one of its Air neighbours would need theta < thetaMin; then the depth
/// that gives that face theta = thetaMin exactly, -thetaMin / (1 - thetaMin) * phi_max (phi_max the largest
/// phi of its Air neighbours), so that every Air face of the cell sees the same lifted surface. Clamping
/// each face's theta alone gave a cell whose centre lies on the surface (phi_c ~ -1e-9 dx) the weight
/// 1/thetaMin on the face to the Air cell above (phi dx) and also on the faces to Air cells beside it at
/// phi ~ 1e-5 dx, where the unclamped ratio is 1e5 : 1; the hydrostatic pressure of a still pool whose
/// surface lies on a row of centres then missed by 1/5 and its surface rows fell at a fifth of gravity
/// (0.16 m/s at 16 cells; 2026-12-24). Callers pass the same kinds and phi as the operator's.
inline float ghostFluidCellPhi(const float* phi, const std::uint8_t* kind, int nx, int ny, int nz, std::size_t c,
                               float thetaMin) {
  const float pc = phi[c];
  if (!(pc < 0.0f)) return pc;
  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * std::size_t(ny);
  const int i = int(c % sy), j = int((c / sy) % std::size_t(ny)), k = int(c / sz);
  constexpr std::uint8_t air = std::uint8_t(CellKind::Air);
  float maxAir = 0.0f;
  auto visit = [&](bool inside, std::size_t n) {
    if (inside && kind[n] == air && phi[n] > maxAir) maxAir = phi[n];
  };
  visit(i > 0, c - 1);
  visit(i < nx - 1, c + 1);
  visit(j > 0, c - sy);
  visit(j < ny - 1, c + sy);
  visit(k > 0, c - sz);
  visit(k < nz - 1, c + sz);
  const double floorDepth = double(thetaMin) / (1.0 - double(thetaMin)) * double(maxAir);
  return double(pc) > -floorDepth ? float(-floorDepth) : pc;
}

/// Rewrites diag and invDiag of every Fluid cell of s that has an Air neighbour: each Air face weighs
/// ghostFluidWeight(ghostFluidCellPhi(c), phi_air) instead of 1, times the face weight when s is weighted (the other
/// neighbours as in buildPoissonSystem). Idempotent
/// (the row is recomputed, not updated), so it can follow a new phi without rebuilding the pattern; cells
/// without Air neighbours keep their values bit for bit. liquidPhi has the grid's shape (invalid_argument
/// otherwise). Parallel over rows.
void applyGhostFluid(PoissonSystem& s, const Array3f& liquidPhi, float thetaMin = kGhostFluidThetaMin);

/// y = A x on all cells (y = 0 off Fluid). x must be 0 off Fluid; x and y must not overlap. Parallel over rows; T = float or double.
template <class T>
void applyPoisson(const PoissonSystem& s, const T* x, T* y);

/// Subtracts from v its mean over each enclosed component (orthogonal projection onto the range of A on
/// those components). Deterministic: the per-component sums use fixed blocks of runs.
template <class T>
void removeEnclosedMeans(const PoissonSystem& s, T* v);

/// Rows (j,k) per parallel block for grid rows of length nx: about 16k cells per block, independent of
/// the thread count (the reductions built on it are deterministic).
inline std::size_t poissonRowGrain(int nx) {
  return std::max<std::size_t>(1, std::size_t(16384) / std::size_t(std::max(nx, 1)));
}

/// Pointers to the centre row (j,k) of x and its four neighbour rows (the zero row beyond a domain side).
template <class T>
struct StencilRow {
  const T* c;
  const T* ym;
  const T* yp;
  const T* zm;
  const T* zp;
  std::size_t base;  ///< linear index of cell (0,j,k)
};

/// The StencilRow of row r = j + ny * k.
template <class T>
inline StencilRow<T> stencilRow(const PoissonSystem& s, const T* x, std::size_t r) {
  const std::size_t sy = std::size_t(s.nx), sz = std::size_t(s.nx) * std::size_t(s.ny);
  const int j = int(r % std::size_t(s.ny)), k = int(r / std::size_t(s.ny));
  const T* zero = reinterpret_cast<const T*>(s.zeroRow.data());
  const std::size_t base = r * sy;
  const T* xc = x + base;
  return StencilRow<T>{xc, j > 0 ? xc - sy : zero, j < s.ny - 1 ? xc + sy : zero, k > 0 ? xc - sz : zero,
                       k < s.nz - 1 ? xc + sz : zero, base};
}

/// Cells per chunk of the row loops: a fixed trip count lets GCC vectorize at -O2 (its "very cheap" cost
/// model only vectorizes loops whose trip count is a known multiple of the vector width).
constexpr int kRowChunk = 8;

/// y = A x on one row (pointers from stencilRow; y must not overlap x); the interior runs in fixed chunks so
/// that it vectorizes.
template <class T>
inline void poissonApplyRow(int nx, const float* __restrict d, const T* __restrict x, const T* __restrict ym,
                            const T* __restrict yp, const T* __restrict zm, const T* __restrict zp,
                            T* __restrict y) {
  auto cell = [&](int i, T left, T right) {
    const T nb = (left + right) + (ym[i] + yp[i]) + (zm[i] + zp[i]);
    y[i] = d[i] > 0.0f ? T(d[i]) * x[i] - nb : T(0);
  };
  if (nx == 1) { cell(0, T(0), T(0)); return; }
  cell(0, T(0), x[1]);
  int i = 1;
  for (; i + kRowChunk <= nx - 1; i += kRowChunk)
    for (int l = 0; l < kRowChunk; ++l) {
      const int c = i + l;
      const T nb = (x[c - 1] + x[c + 1]) + (ym[c] + yp[c]) + (zm[c] + zp[c]);
      y[c] = d[c] > 0.0f ? T(d[c]) * x[c] - nb : T(0);
    }
  for (; i < nx - 1; ++i) cell(i, x[i - 1], x[i + 1]);
  cell(nx - 1, x[nx - 2], T(0));
}

/// The face weights around row r = j + ny k of a weighted system: x has nx+1 entries (face i is the low
/// face of cell i), ylo/yhi and zlo/zhi nx each (the faces below/above the row in y and in z).
struct FaceRowWeights {
  const float* x;
  const float* ylo;
  const float* yhi;
  const float* zlo;
  const float* zhi;
};

inline FaceRowWeights faceRowWeights(const PoissonSystem& s, std::size_t r) {
  const std::size_t nx = std::size_t(s.nx), ny = std::size_t(s.ny);
  const std::size_t j = r % ny, k = r / ny;
  const float* y = s.weights.y.ptr() + nx * (j + (ny + 1) * k);
  const float* z = s.weights.z.ptr() + r * nx;
  return FaceRowWeights{s.weights.x.ptr() + r * (nx + 1), y, y + nx, z, z + nx * ny};
}

/// poissonApplyRow with face weights W (faceRowWeights). With every weight 1 it performs the same
/// operations in the same order, so it is bit-identical to the unit kernel.
template <class T>
inline void poissonApplyRowWeighted(int nx, const float* __restrict d, const FaceRowWeights& W,
                                    const T* __restrict x, const T* __restrict ym, const T* __restrict yp,
                                    const T* __restrict zm, const T* __restrict zp, T* __restrict y) {
  const float* __restrict wx = W.x;
  const float* __restrict wyl = W.ylo;
  const float* __restrict wyh = W.yhi;
  const float* __restrict wzl = W.zlo;
  const float* __restrict wzh = W.zhi;
  auto cell = [&](int i, T left, T right) {
    const T nb = (T(wx[i]) * left + T(wx[i + 1]) * right) + (T(wyl[i]) * ym[i] + T(wyh[i]) * yp[i]) +
                 (T(wzl[i]) * zm[i] + T(wzh[i]) * zp[i]);
    y[i] = d[i] > 0.0f ? T(d[i]) * x[i] - nb : T(0);
  };
  if (nx == 1) { cell(0, T(0), T(0)); return; }
  cell(0, T(0), x[1]);
  int i = 1;
  for (; i + kRowChunk <= nx - 1; i += kRowChunk)
    for (int l = 0; l < kRowChunk; ++l) {
      const int c = i + l;
      const T nb = (T(wx[c]) * x[c - 1] + T(wx[c + 1]) * x[c + 1]) + (T(wyl[c]) * ym[c] + T(wyh[c]) * yp[c]) +
                   (T(wzl[c]) * zm[c] + T(wzh[c]) * zp[c]);
      y[c] = d[c] > 0.0f ? T(d[c]) * x[c] - nb : T(0);
    }
  for (; i < nx - 1; ++i) cell(i, x[i - 1], x[i + 1]);
  cell(nx - 1, x[nx - 2], T(0));
}

/// y = A x on row r of s, through the unit or the weighted kernel.
template <class T>
inline void poissonApplyRowOf(const PoissonSystem& s, const StencilRow<T>& R, std::size_t r, T* y) {
  if (s.weighted && !s.rowUnit[r])
    poissonApplyRowWeighted(s.nx, s.diag.ptr() + R.base, faceRowWeights(s, r), R.c, R.ym, R.yp, R.zm, R.zp,
                            y + R.base);
  else
    poissonApplyRow(s.nx, s.diag.ptr() + R.base, R.c, R.ym, R.yp, R.zm, R.zp, y + R.base);
}

}  // namespace mb
