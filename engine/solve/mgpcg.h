#pragma once
/// \file
/// Multigrid-preconditioned conjugate gradients for the pressure Poisson problem of poisson.h, after
/// McAdams, Sifakis, Teran 2010, "A parallel multigrid Poisson solver for fluids simulation on large grids"
/// (SCA 2010). The preconditioner is one V-cycle:
///  - levels coarsen by 2 per axis (ceil, so any size works); a coarse cell is Air (Dirichlet) if any child
///    is Air, else Fluid if any child is Fluid, else Solid (their section 3); domain sides keep their kind.
///    On the far side of an odd axis a coarse cell covers one fine cell: beyond an Open side its missing
///    half is air, so it is Air, exactly as if the grid were padded with Air cells there (a Wall's missing
///    half is Solid, which changes nothing). Left Fluid, those layers put the coarse levels' Dirichlet side
///    half a cell beyond the fine one and the odd grids converged slowly: 12 iterations at 81 x 121 x 81
///    against 7 at 80 x 120 x 80 (5 open sides), now 8; Fig. 1's 121 x 193 x 121 with its sheet 13 -> 10;
///    each level is rediscretized with the same 7-point operator (unit spacing); with per-face weights
///    (variable density, closed shell faces) a coarse face's weight is the mean of the 2 x 2 fine faces it
///    covers (2 or 1 on the far side of an odd axis), each full-weighted with its two neighbours along the
///    axis (mgpcg.cpp coarsenFaceWeights), so unit weights coarsen to unit weights on any size;
///  - smoothing: damped Jacobi, the same number of sweeps before and after the coarse correction, so the
///    V-cycle is a symmetric operator and CG stays valid; then red-black Gauss-Seidel sweeps on a band
///    around the irregular cells (McAdams et al. smooth their boundary region more), forward after the
///    pre-smoothing and backward before the post-smoothing, which keeps the V-cycle symmetric. Irregular: a
///    face to a Solid cell (a Neumann wall the coarse levels see only where a whole block is Solid) or a
///    face of weight != 1 (a density jump, a closed shell face). Before closed faces entered the transfers
///    (below), the band was what kept a 0.6 m sheet in a 121 x 193 x 121 smoke at 20 iterations (28-39
///    without it, 8-14 without the sheet); with them it saves 1-2 iterations around a sheet and 2 around
///    solid bodies (tests/solve/mgpcg_test.cpp). The free surface is not
///    in the band: there it saved 1-2 of 8-9 iterations and cost more than they did (a liquid's surface is
///    a large part of its cells);
///  - transfers: cell-centred trilinear prolongation P (weights 3/4, 1/4 per axis, clamped at the domain
///    sides), restriction R = P^T / 2 (the /8 of the transpose times the 4 between unit-spacing operators);
///    closed faces (a sheet) enter them (MgpcgOptions::closedFaceTransfers): a closed face inside a coarse
///    cell closes that cell's upper face on the coarse level, so every level keeps the sheet, displaced by
///    at most half a coarse cell, and the coarse cell stands for its lower child's side; a fine cell then
///    interpolates along an axis only from the coarse cells whose side it reaches without crossing a closed
///    face (the one alone, weight 1, where only one does), R following as P^T / 2. Averaged away instead,
///    the sheet left the coarse levels coupling its two sides and the transfers mixing them: the sheet's
///    jump was corrected from the wrong side at every scale, which the band below only partly repaired
///    (Fig. 1's grid and sheet, a smooth right-hand side: 17 iterations, 9 now, 9 without the sheet).
///    Solid cells' faces count as closed faces here (the finest level's weights with them closed are what
///    the coarsening and the transfers read; the coarse levels are then weighted): a wall of Solid cells one
///    or two cells thick was lost on the coarse levels as a sheet was (a coarse cell is Fluid if any child
///    is), 27 iterations at that grid against 9; ten rigid cubes and a table at 128^3, 11 -> 7;
///  - free surface (ghost fluid, poisson.h): only the finest level carries the sub-cell 1/theta diagonal
///    (and so its Jacobi smoother, whose invDiag follows it); the coarse levels are rediscretized from
///    the cell kinds alone with Air winning, as McAdams et al. do. The V-cycle is then not the inverse of
///    a coarse model of the fine operator near the surface, but it is still the same symmetric sweep
///    pattern around an SPD coarse solve, so it stays a symmetric positive definite preconditioner;
///    damped Jacobi stays a convergent smoother because every row keeps diag >= sum |off-diagonals|;
///  - coarsest level (<= ~512 cells) solved exactly by CHOLMOD (SuiteSparse, engine/solve/cholmod_solver.h),
///    factored at setup when its pattern changed; enclosed components there are pinned at one cell and
///    re-projected to mean zero.
/// CG vectors are double (x, r, p, q): float CG cannot reach a true relative residual of 1e-6 at 128^3 for
/// smooth right-hand sides (the float matvec of a smooth vector loses ~12 eps / lambda_min). The V-cycle
/// runs in float. beta uses the Polak-Ribiere form, which tolerates the float preconditioner's rounding.
/// Dot products are deterministic (fixed blocks, combined in order): same result at any thread count.
#include "engine/grid/array3.h"
#include "engine/grid/grid.h"
#include "engine/solve/poisson.h"

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

namespace mb {

/// A symmetric positive semi-definite low-rank addition J^T C J to the Poisson operator: J is 6 x cells,
/// given by its nonzero columns (`cells`, and 6 values per cell in `J`), C a symmetric 6 x 6 matrix
/// (row-major). The variational rigid-body coupling (engine/fluid/coupling.h) adds one per body: the
/// body's six velocities, eliminated, couple every cell around it.
struct LowRankTerm {
  std::vector<std::uint32_t> cells;
  std::vector<std::array<double, 6>> J;
  std::array<double, 36> C{};
};

/// Knobs of the MGPCG solve.
struct MgpcgOptions {
  double tolerance = 1e-6;  ///< stop when ||b - A x||_2 <= tolerance * ||b||_2 (b after projection)
  int maxIterations = 100;
  int smoothingSweeps = 2;  ///< Jacobi sweeps before and after the coarse correction (V(s,s))
  float jacobiWeight = 6.0f / 7.0f;  ///< optimal damping of Jacobi as a 3D 7-point smoother (2d / (2d+1))
  int coarsestMaxCells = 512;  ///< stop coarsening once a level has at most this many cells
  /// Boundary smoothing (McAdams et al. 2010 smooth their boundary cells more): red-black Gauss-Seidel
  /// sweeps, forward after the pre-smoothing and backward before the post-smoothing, on the Fluid cells
  /// within `bandRadius` cells (box distance) of a Fluid cell with a face to a Solid cell or a face of weight
  /// != 1 to another Fluid cell (a closed shell face, a density jump). 0 turns it off.
  int bandSweeps = 4;
  int bandRadius = 2;  ///< needs setup() to change
  /// Closed faces (weight 0: a sheet; and every face of a Solid cell) in the transfers: a closed face
  /// inside a coarse cell closes that cell's upper face on the coarse level, and no fine cell interpolates
  /// from (or restricts to) a coarse cell whose side of a closed face it does not reach. Off: the coarse
  /// levels average sheets and thin solids away (the 2026-12-24 behaviour, kept to measure against).
  /// Needs setup() to change.
  bool closedFaceTransfers = true;
};

/// What a solve did. `finite` is false when the residual became NaN/Inf (then x is not usable); the solve
/// stops at once instead of spinning to maxIterations.
struct MgpcgStats {
  int iterations = 0;
  double relativeResidual = 0.0;  ///< true residual ||b - A x|| / ||b|| recomputed at the end (0 if b = 0)
  bool converged = false;
  bool finite = true;
};

/// The solver. setup() once per cell-kind pattern (builds the hierarchy, factors the coarsest level); solve()
/// then allocates nothing grid-sized. A liquid changes the pattern every substep, so setup() is made cheap
/// for a new pattern on the same grid: every buffer is reused without refilling, the component search and
/// the per-level kind coarsening are parallel passes over rows, rows of unit weights and rows far from any
/// Solid cell skip the per-face work (coarsened weights, the Solid cells' closed faces, the band's
/// dilation), and the coarsest factor is kept when that level's pattern is unchanged. The result is
/// bit-identical to a fresh solver's for the same pattern (a moving solid or a liquid: a new pattern every
/// substep, so this is paid every substep).
class MgpcgSolver {
 public:
  MgpcgSolver();
  ~MgpcgSolver();
  MgpcgSolver(const MgpcgSolver&) = delete;
  MgpcgSolver& operator=(const MgpcgSolver&) = delete;

  /// Builds the hierarchy for cell kinds `kind` (CellKind per cell) and domain sides `boundary`. With
  /// `liquidPhi` (cell-centred liquid level set, phi < 0 liquid) the finest level gets the ghost-fluid
  /// diagonal of applyGhostFluid(); the cell kinds are still the caller's (see liquidCellKinds()).
  /// `weights` (poisson.h FaceWeights, optional): per-face coefficients of the finest operator, e.g. 1/rho
  /// of variable-density coupling or 0 on faces a thin shell closes. Coarse levels get coarsened weights
  /// (the mean of the 2 x 2 fine faces a coarse face covers, each full-weighted along its axis; a closed
  /// fine face on a coarse face keeps it closed) with the Jacobi diagonal and the coarsest factorization
  /// following; transfers are unchanged, so the V-cycle stays symmetric.
  void setup(const Array3u8& kind, const DomainBoundary& boundary, const MgpcgOptions& options = {},
             const Array3f* liquidPhi = nullptr, float thetaMin = kGhostFluidThetaMin,
             const FaceWeights* weights = nullptr);

  /// A new liquid phi for the same cell-kind pattern: rewrites the finest level's ghost-fluid diagonal
  /// only (coarse levels depend on the kinds alone), which costs one pass over the grid instead of a setup.
  /// When the finest level is also the coarsest (tiny grids) its factorization is redone.
  void updateGhostFluid(const Array3f& liquidPhi, float thetaMin = kGhostFluidThetaMin);

  /// Solves A x = b. b (nx,ny,nz) is read at Fluid cells only; on enclosed components its mean is removed
  /// first (so x solves the compatible problem and has mean zero there). x is resized and overwritten
  /// (starts from zero: no dependence on history). Throws std::logic_error if setup() has not been called.
  MgpcgStats solve(const Array3d& b, Array3d& x);

  /// Low-rank terms added to the operator of the next solve() calls (until replaced; setup() clears them).
  /// Columns at cells that are not unknowns (Fluid) are ignored. The V-cycle does not see them: CG takes
  /// a few more iterations per term (at most its rank in exact arithmetic).
  /// An enclosed component the terms reach is no longer singular (its constant moves what the terms stand
  /// for: a sheet closing a pocket of air), except in combinations the terms do not see; the solve
  /// makes b compatible with that range and the preconditioner adds the exact inverse on those
  /// components' constants.
  void setLowRank(std::vector<LowRankTerm> terms);

  /// Changes tolerance / iteration limit / smoothing without a new setup (coarsestMaxCells needs setup()).
  void setOptions(const MgpcgOptions& options);
  const MgpcgOptions& options() const;

  /// The finest level's operator (valid after setup()).
  const PoissonSystem& system() const;
  int levelCount() const;
  /// How many times the coarsest level has been factored. setup() keeps the factor when the new coarsest
  /// pattern (kinds, sides) equals the factored one, which for a liquid is most substeps: the coarsest
  /// level (<= coarsestMaxCells) sees a fine-level change only when a whole block of 2^L cells flips.
  int coarseFactorizations() const;
  bool isSetUp() const;

  /// Applies the V-cycle preconditioner once: z = M r (float, for tests of symmetry).
  void applyPreconditioner(const Array3d& r, Array3d& z);

 private:
  void setLowRankComponents();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mb
