#pragma once
/// \file
/// Level-set evolution on cell-centred Array3f level sets (phi < 0 inside, world units), written once for
/// the liquid surface, fire's blue core and the solids' material level set:
///  - advection phi_t + u . grad phi = 0 through a MAC velocity,
///  - motion in the normal direction phi_t + V |grad phi| = 0 (melting/burning fronts, fire's core),
///  - PDE reinitialization phi_t + S(phi0)(|grad phi| - 1) = 0 (Sussman, Smereka, Osher 1994) with the
///    sub-cell fix of Russo & Smereka 2000 ("A remark on computing distance functions"), an alternative
///    to the fast sweeping of reinit.h that keeps all information local (no serial sweeps).
/// All three use HJ-WENO5 spatial derivatives (hj_weno.h) and the third-order TVD Runge-Kutta scheme of
/// Shu & Osher 1988 (Osher & Fedkiw section 3.5):
///   phi1 = phi + dt L(phi),  phi2 = 3/4 phi + 1/4 (phi1 + dt L(phi1)),  phi^{n+1} = 1/3 phi + 2/3 (phi2 + dt L(phi2)).
/// Each stage is one parallel pass over x-rows into a back buffer; no reductions except the order-free
/// CFL maximum, so results are bit-identical at any thread count. Stencils reaching past the domain
/// boundary are clamped to the outermost cell (zero-gradient extension).
#include <cstdint>
#include <vector>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"

namespace mb {

/// Buffers of the evolution tools, allocated on first use (or when the shape changes) and then reused.
struct LevelSetWorkspace {
  Array3f stage1, stage2;   ///< Runge-Kutta stage values
  Array3f uc, vc, wc;       ///< MAC velocity averaged to cell centres (advection)
  Array3f phiInit;          ///< reinitialization: the level set before reinitializing (sign, sub-cell target)
  Array3f target;           ///< reinitialization: Russo-Smereka distance of the interface cells
  Array3u8 interfaceCell;   ///< reinitialization: 1 where a 6-neighbour has the opposite sign
  std::vector<std::uint32_t> bandRuns;  ///< band-limited tools: (x-row, first cell, end cell) triples
  Array3u8 bandMask, bandMaskTmp;       ///< band-limited tools: the dilated band
};

/// Advects phi through the MAC velocity u (nx+1,ny,nz), v (nx,ny+1,nz), w (nx,ny,nz+1) over dt with
/// HJ-WENO5 upwinded per axis by the sign of the cell-centred velocity component and TVD-RK3. The
/// velocity is averaged from the faces to the cell centres once (frozen over dt). dt is split into equal
/// substeps with (|u|+|v|+|w|) dt_sub / dx <= cfl (0.5 is safe for RK3/WENO5). Returns the substep count;
/// throws std::invalid_argument when the face arrays do not match phi's shape.
int advectLevelSet(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                   Array3f& phi, LevelSetWorkspace& ws, double cfl = 0.5);

/// Band-limited advectLevelSet for large grids whose interface occupies few cells: only cells with
/// |phi| < bandCells dx evolve (the same HJ-WENO5 + TVD-RK3 update, the same substeps); the others keep
/// their sign and are clamped to +-bandCells dx. The band is rebuilt around the moving interface after
/// every cell of motion of the fastest point, so bandCells >= 4 keeps the interface out of reach of the
/// band's edge (WENO5 reads 3 cells). Inside the band, where the dense run's values are within the band
/// too, the result equals advectLevelSet's up to the influence of the clamped far values; pair it with
/// reinitializePde (narrowBand, the same or a smaller band) as for the dense run. Returns the substeps.
/// A liquid's open domain sides, for advectLevelSetBand: where the flow enters the domain through an open
/// side faster than `tolerance` (m/s) beside a liquid boundary cell, it brings air, not more of that
/// liquid (PhysBAM's BOUNDARY_PHI_WATER; the tolerance there is g times a frame of 1/24 s). Wall sides
/// carry no normal flow and keep the zero-gradient extension.
struct OpenSideInflow {
  DomainBoundary boundary{};
  double tolerance = 0.0;
};

/// With `inflow`, the open sides' ghost values follow OpenSideInflow; without it, every side is a
/// zero-gradient extension.
int advectLevelSetBand(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                       Array3f& phi, LevelSetWorkspace& ws, double bandCells, double cfl = 0.5,
                       const OpenSideInflow* inflow = nullptr);

/// Moves the level set along its normal with the cell-centred speed V (world units per second, > 0
/// moves the interface toward phi > 0, i.e. grows the inside): phi_t + V |grad phi| = 0, Godunov's
/// Hamiltonian with HJ-WENO5 one-sided differences (Osher & Fedkiw eq. 6.3-6.4) and TVD-RK3. Substeps
/// keep sqrt(3) max|V| dt_sub / dx <= cfl. Returns the substep count; the speed field must have
/// phi's shape (std::invalid_argument otherwise).
int evolveNormalSpeed(const GridShape& g, const Array3f& speed, double dt, Array3f& phi, LevelSetWorkspace& ws,
                      double cfl = 0.5);
/// The same with one speed for every cell.
int evolveNormalSpeed(const GridShape& g, float speed, double dt, Array3f& phi, LevelSetWorkspace& ws,
                      double cfl = 0.5);

/// Options of reinitializePde.
struct PdeReinitOptions {
  int bandCells = 5;       ///< distances are made correct out to this many cells and clamped beyond
  double cfl = 0.5;        ///< pseudo-time step dtau = cfl dx / sqrt(3)
  /// Pseudo-time steps; 0 picks ceil(1.5 bandCells dx / dtau) + 2 (28 for the default band): the front of
  /// correct distances moves at unit speed but WENO smears it, so covering the band once is not enough
  /// (a 3x too steep plane is still 0.14 dx off at the band's 4th cell after 20 steps, 0.014 dx after 28).
  int iterations = 0;
  /// Iterate only the cells with |phi0| < bandCells dx (the narrow band; the others take +-bandCells dx,
  /// which the final clamp would give them anyway). Off: every cell iterates (the dense default).
  bool narrowBand = false;
  /// narrowBand only: the iterated cells are those with |phi0| < bandCells dx dilated by this many cells.
  /// 3 (WENO5's reach) lets the band's edge see evolving neighbours as in the dense run; 1 is enough for
  /// the band to take in cells an advection left at the clamp, and since distances flow outward from the
  /// interface the cells near it hardly change (within 3 dx of a distorted sphere: 1e-3 dx), at 14/18 of
  /// the cost for a 6-cell band. Beyond the iterated cells phi is held at +-bandCells dx.
  int bandDilation = 3;
  /// The interface cells (the sub-cell fix below) are found and measured with phi continued linearly
  /// beyond the domain (phi_-1 = 2 phi_0 - phi_1) instead of repeating the boundary cell's value. A surface
  /// between a wall and the first cell centres (a liquid film thinner than half a cell on the floor: phi_0 > 0,
  /// rising away from the wall, |phi_-1| > |phi_0| so the zero lies inside the domain) then makes the wall
  /// cell an interface cell, which keeps its value and so its liquid fraction 1/2 - phi/dx; with the
  /// repeated value no cell sees that surface, and each reinitialization takes the film away. The WENO
  /// stencils keep the repeated value: continued linearly there too, a dry wall cell beside
  /// such a film is pulled toward the surface the continuation implies below the wall, and films creep
  /// along dry walls (scenes/enright.json at 50^3: +57% over the period, 4x the positive particles).
  /// Off: the repeated value alone (the solids' material level sets).
  bool linearGhosts = false;
};

/// Reinitializes phi toward signed distance by iterating phi_tau + S(phi0)(|grad phi| - 1) = 0 in pseudo
/// time (Sussman, Smereka, Osher 1994) with S = sign(phi0), Godunov + HJ-WENO5 + TVD-RK3. The cells next
/// to the interface (a 6-neighbour of the other sign; phi >= 0 counts as positive) instead relax to the
/// Russo-Smereka sub-cell distance D = dx phi0 / Dphi0, Dphi0 = max(|central undivided gradient|, the
/// one-sided undivided differences, 1e-30): phi_tau = -(S |phi| - D) / dx. D depends on phi0 only, so
/// the zero isocontour cannot drift however many iterations run (exact for a linear phi0). The result
/// is clamped to +-bandCells dx. Dense over the grid: ~3 x iterations WENO passes. Returns the
/// iteration count.
int reinitializePde(const GridShape& g, Array3f& phi, LevelSetWorkspace& ws, const PdeReinitOptions& opt = {});

}  // namespace mb
