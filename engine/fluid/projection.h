#pragma once
/// \file
/// The pressure projection of the fluid step (the paper's section III, eq. 2-4, after Fedkiw, Stam, Jensen
/// 2001 and Nguyen, Fedkiw, Jensen 2002 for the divergence source): solve
///   div (dt/rho grad p) = div u* - S,    u = u* - dt/rho grad p,
/// on the MAC grid, with the solid velocity on faces touching a Solid cell or a Wall side (the paper's
/// section VIII: the fluid sees the solid through its boundary velocity) and p = 0 at Air cells and beyond
/// Open sides. The Poisson solve is MGPCG (engine/solve/mgpcg.h) or a direct CHOLMOD factorization.
///
/// Liquids (the paper's section VI; Enright, Marschner, Fedkiw 2002): projectFreeSurface() takes a
/// liquid level set phi (cell-centred, phi < 0 liquid). Non-Solid cells are Fluid where phi < 0 and Air
/// elsewhere; p = 0 at the sub-cell zero of phi on every Fluid-Air edge (ghost fluid, Gibou et al. 2002):
/// the operator's diagonal takes 1/theta for that face (engine/solve/poisson.h) and the face velocity is
/// updated with the same one-sided difference, u -= dt/rho (0 - p_c) / (theta dx) (sign by the side the
/// liquid is on), so the liquid cells end divergence free to the solver tolerance and a hydrostatic pool
/// with its surface anywhere inside a cell is an exact discrete equilibrium.
///
/// Face weights (poisson.h FaceWeights, optional): the variable-density projection of two-way solid-fluid
/// coupling (the paper's section VIII, after Guendelman, Selle, Losasso, Fedkiw 2005), with w_f = density /
/// rho_f for the face density rho_f (the fluid's or the solid's) and `density` the reference: the operator
/// is div (w grad) and the update u_f -= dt/density * w_f (p_n - p_c)/dx uses the same w_f, so the result is
/// discretely divergence free. A face of weight 0 is closed (a thin shell crossing it): it takes the solid
/// velocity like the faces of Solid cells.
#include "engine/grid/array3.h"
#include "engine/grid/grid.h"
#include "engine/levelset/extrapolate.h"
#include "engine/solve/cholmod_solver.h"
#include "engine/solve/mgpcg.h"

#include <cstdint>
#include <vector>

namespace mb {

/// A face between a Fluid and an Air cell (linear face index of its axis): sign +1 if the Fluid cell is on
/// its low side (u += w phi_c), -1 if on its high side (u -= w phi_c), w = 1/theta (ghost fluid).
struct FreeSurfaceFace {
  std::size_t face, fluidCell, airCell;
  int sign;
};

/// How the projection solves its Poisson problem.
struct ProjectionOptions {
  enum class Method { MGPCG, Cholmod };
  Method method = Method::MGPCG;
  double tolerance = 1e-6;  ///< relative residual (2-norm of the right-hand side) for MGPCG
  int maxIterations = 100;
  /// Free surface only: true puts p = 0 at the sub-cell interface (ghost fluid); false at the Air cells'
  /// centres (theta = 1 everywhere: the surface snaps up to the next cell centre, by up to one dx).
  bool ghostFluid = true;
  float thetaMin = kGhostFluidThetaMin;  ///< clamp of theta (see poisson.h for the choice)
};

/// Cell kinds of a liquid: Solid where `solidMarks` (if given, same shape) is CellKind::Solid; otherwise
/// Fluid where liquidPhi < 0 and Air where liquidPhi >= 0 (the interface itself is Air: a cell exactly on
/// it would have theta = 0). `kind` is resized to phi's shape.
void liquidCellKinds(const Array3f& liquidPhi, const Array3u8* solidMarks, Array3u8& kind);

/// What one projection did.
struct ProjectionStats {
  int iterations = 0;             ///< CG iterations (0 for Cholmod)
  double relativeResidual = 0.0;  ///< true ||b - A p|| / ||b|| of the solve
  double maxDivergence = 0.0;     ///< after: max over Fluid cells of |div u - source|, in 1/s
  double seconds = 0.0;           ///< wall time of project(), setup included
  bool converged = true;          ///< false if MGPCG hit maxIterations before the tolerance
  bool setupDone = false;         ///< true if this call rebuilt the solver (new cell-kind pattern)
};

/// The projection tool. Owns the solver and every grid-sized buffer; re-runs the solver setup only when
/// the grid shape, the boundary or the cell-kind pattern changes.
class PressureProjector {
 public:
  /// Makes u, v, w (MAC faces: u is (nx+1,ny,nz), v (nx,ny+1,nz), w (nx,ny,nz+1)) discretely divergence
  /// free, or equal to `divergenceSource` (per cell, 1/s) at Fluid cells when given, by u -= dt/rho grad p.
  /// Faces between a Solid cell and anything, and faces on Wall sides, are set to the solid velocity: the
  /// normal component from solidU/solidV/solidW (same face layouts) when given, else 0. Faces between Fluid
  /// and Air cells, and Open-side faces of Fluid cells, are free (ghost p = 0). Faces between two non-Fluid
  /// cells that are not solid faces are left as they are.
  /// `pressure` (nx,ny,nz) receives p in units of density * dx^2 / dt^2 (0 off Fluid). The solve starts
  /// from zero every time, so the result depends on the state only (determinism, resume).
  /// On an enclosed fluid region (no Air, no Open side) the compatible part of the right-hand side is
  /// solved: its mean over the region (the net inflow of the given solid velocities, or rounding) stays in
  /// the divergence, and shows in maxDivergence.
  /// `weights` (optional, MAC face layouts): per-face coefficients w_f = density / rho_f (see the file
  /// comment); faces of weight 0 are solid faces. The solver is rebuilt when the weights differ from the
  /// last call's (compared in full, about a millisecond at 128^3).
  /// Throws std::runtime_error("pressure solve: ...") naming the iteration and the first non-finite cell
  /// if the residual becomes non-finite (NaN/Inf input); std::invalid_argument for mismatched shapes and
  /// negative or non-finite weights.
  ProjectionStats project(const GridShape& shape, const Array3u8& cellKind, const DomainBoundary& boundary,
                          double dt, double density, Array3f& u, Array3f& v, Array3f& w, Array3f& pressure,
                          const Array3f* divergenceSource = nullptr, const Array3f* solidU = nullptr,
                          const Array3f* solidV = nullptr, const Array3f* solidW = nullptr,
                          const FaceWeights* weights = nullptr);

  /// The free-surface projection of a liquid: cell kinds from `liquidPhi` and the Solid cells of
  /// `solidMarks` (liquidCellKinds(); other values there are ignored), p = 0 at the sub-cell interface
  /// (ghost fluid, ProjectionOptions::ghostFluid), otherwise as project(): solid faces take the solid
  /// velocity, Wall and Open sides as given, `divergenceSource` at Fluid cells. Gravity and other forces are
  /// the caller's (add them to u, v, w first). Faces between two Air cells are left as they are: follow
  /// with extrapolateMacVelocity() (engine/levelset/extrapolate.h) to give them the liquid's velocity.
  /// The solver hierarchy is rebuilt only when the Fluid/Air/Solid pattern changes; a new phi with the
  /// same pattern rewrites the finest level's diagonal only. With MGPCG the system is the Fluid cells'
  /// bounding box grown by one cell (Air is Dirichlet and carries no unknowns), so the solve's cost follows
  /// the liquid, not the grid. `pressure` is 0 at Air and Solid cells. `weights` as in project(); on a
  /// Fluid-Air face the ghost-fluid term is w_f / theta.
  ProjectionStats projectFreeSurface(const GridShape& shape, const Array3f& liquidPhi, const Array3u8& solidMarks,
                                     const DomainBoundary& boundary, double dt, double density, Array3f& u,
                                     Array3f& v, Array3f& w, Array3f& pressure,
                                     const Array3f* divergenceSource = nullptr, const Array3f* solidU = nullptr,
                                     const Array3f* solidV = nullptr, const Array3f* solidW = nullptr,
                                     const FaceWeights* weights = nullptr);

  /// The cell kinds of the last projectFreeSurface() call.
  const Array3u8& liquidKinds() const { return liquidKind_; }

  void setOptions(const ProjectionOptions& options);
  const ProjectionOptions& options() const { return options_; }
  /// The MGPCG solver (after the first MGPCG projection), e.g. for its level count.
  const MgpcgSolver& solver() const { return mgpcg_; }

  /// After projectFreeSurface(): extends the liquid's velocity into the air (extrapolateMacVelocity over
  /// bandCells), zeroes the faces beyond the band, and gives the solid faces (walls, obstacles, as in the
  /// last projection) the solid velocity again. Returns the faces the extension wrote.
  std::size_t extendLiquidVelocity(const GridShape& shape, const Array3f& liquidPhi, int bandCells, Array3f& u,
                                   Array3f& v, Array3f& w, MacExtrapolationWorkspace& ws,
                                   const Array3f* solidU = nullptr, const Array3f* solidV = nullptr,
                                   const Array3f* solidW = nullptr) const;

 private:
  /// Faces between a Solid cell and anything, and on Wall sides, take the solid velocity (0 without one).
  void imposeSolidFaces(Array3f& u, Array3f& v, Array3f& w, const Array3f* solidU, const Array3f* solidV,
                        const Array3f* solidW) const;

  ProjectionOptions options_;
  // Cached pattern.
  int nx_ = -1, ny_ = -1, nz_ = -1;
  DomainBoundary boundary_{};
  Array3u8 kind_;
  bool weighted_ = false;  // the cached pattern has face weights (weights_)
  FaceWeights weights_;    // the last call's weights (full grid), part of the pattern
  bool mgpcgReady_ = false, cholmodReady_ = false;
  MgpcgSolver mgpcg_;
  CholmodPoissonSolver cholmod_;
  PoissonSystem directSys_;  // the operator of the Cholmod method (residual check)
  Array3d rhs_, phi_, resid_;
  /// Per axis, the faces that take the solid velocity (Solid on a side, or on a Wall side), in increasing
  /// order; built with the pattern, so the per-step passes need no per-face classification.
  std::vector<std::size_t> solidFaces_[3];
  std::vector<std::vector<std::size_t>> solidParts_;  // collectSolidFaces' per-plane lists (kept)
  std::vector<double> zeroRow_;  // nx zeros: phi beyond the domain sides
  // Free surface.
  Array3u8 liquidKind_;  // kinds derived from the liquid phi (projectFreeSurface)
  bool ghost_ = false;   // the cached pattern carries the ghost-fluid diagonal
  std::vector<FreeSurfaceFace> surfaceFaces_[3];  // per axis, built with the pattern
  std::vector<std::vector<FreeSurfaceFace>> surfaceParts_;  // collectSurfaceFaces' per-plane lists (kept)
  std::vector<float> surfaceValues_[3];  // the ghost-fluid face values of one projection
  // Free surface with MGPCG: the solve runs on the Fluid cells' bounding box grown by one cell (Air cells
  // are Dirichlet and carry no unknowns, so the rest of the grid adds nothing to the system).
  bool boxed_ = false;
  int boxLo_[3] = {0, 0, 0}, boxHi_[3] = {0, 0, 0};  // [lo, hi) per axis
  Array3u8 boxKind_;
  Array3f boxPhi_;
  Array3d boxRhs_, boxX_;
  FaceWeights boxWeights_;  // weights_ on the box's faces

  ProjectionStats projectImpl(const GridShape& shape, const Array3u8& cellKind, const DomainBoundary& boundary,
                              const Array3f* liquidPhi, double dt, double density, Array3f& u, Array3f& v,
                              Array3f& w, Array3f& pressure, const Array3f* divergenceSource,
                              const Array3f* solidU, const Array3f* solidV, const Array3f* solidW,
                              const FaceWeights* weights);
};

/// Buffers of makeAirBandDivergenceFree, reused across calls: a projector of its own (the band's pattern
/// changes every substep and must not evict the liquid projection's cached solver), the band's cell kinds,
/// the held face values and the potential.
struct AirBandWorkspace {
  PressureProjector projector;
  Array3u8 kind;
  Array3f heldU, heldV, heldW, potential;
};

/// Divergence-free extension of a liquid's velocity into the air (after PressureProjector::
/// extendLiquidVelocity). The constant extension along the normal (n . grad u = 0) is not divergence
/// free: where the surface is curved, or two surfaces approach (a wave falling back onto the film), its
/// divergence in the air cells next to the liquid is of the order of the velocity jump over a cell,
/// whatever dx is, and the level set and the particles, advected through the faces on both sides of the
/// interface, lose or gain volume at that rate (measured on the dam break, liquid plus spray over 2 s:
/// -16% -> -2% at 32 x 16 x 16, -14% -> -10% at 48 x 24 x 24; at 64 x 32 x 32 the loss, -12%, has
/// another cause). Here the Air cells within bandCells dx of the surface (0 <= liquidPhi <= bandCells dx,
/// not Solid in `solidMarks`) are the unknowns of one Poisson solve, u -= grad q, with every face of a
/// liquid cell (liquidPhi < 0) or a Solid cell and the Wall sides held at their current values (the
/// liquid's projected velocity, the solid's; the faces the liquid projection made divergence free stay
/// exactly as they are) and q = 0 in the Air beyond the band and at Open sides: the band's faces then
/// change as little as a gradient can while making every band cell divergence free. An air region
/// enclosed by liquid and walls (a trapped bubble) is compatible: its held faces carry no net flux (the
/// liquid's cells are divergence free and the walls are closed), so the solve removes all of its
/// divergence. The solver and tolerance are `options`' (no ghost fluid: the interface is not a boundary
/// of the band, its faces are held). Returns the band solve's statistics (maxDivergence over the band).
ProjectionStats makeAirBandDivergenceFree(const GridShape& shape, const Array3f& liquidPhi, const Array3u8& solidMarks,
                                          const DomainBoundary& boundary, int bandCells,
                                          const ProjectionOptions& options, Array3f& u, Array3f& v, Array3f& w,
                                          AirBandWorkspace& ws);

}  // namespace mb
