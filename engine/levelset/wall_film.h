#pragma once
/// \file
/// A liquid film thinner than a cell on the floor (the wall gravity points at), transported conservatively.
///
/// Where a liquid spreads over the floor thinner than a cell (a jet's landing, a surge's tip), the cell-
/// centred level set holds it only as the first row's phi between -dx/2 and dx/2, its liquid fraction
/// f = 1/2 - phi/dx. Advecting phi (HJ-WENO5) blends a film's edge with the dry floor's distances, which
/// lie above dx/2, and the blend's fraction, clamped at 0, is lost: in a tap's radial film the advection
/// destroyed 65% of what flowed into the floor rows (docs/VALIDATION.md). This tool redoes, for the first
/// row's cells that hold such a film before and after the advection (the row above dry, phi >= dx/2), the
/// update in flux form: f_new = f - dt/dx sum over the cell's tangential faces of u_face f_face, f_face the
/// upwind cell's fraction moved toward the downwind one's by half the minmod-limited slope (second-order
/// TVD upwind, as for a volume-of-fluid film height), and writes phi = (1/2 - f_new) dx back. The film's
/// volume then changes only through its edges' fluxes: out of open sides, and to and from the thicker
/// liquid beside it, which the advection moves as before. What a film sends into thicker liquid is not
/// added there: the projection counts that face of the liquid cell as wet, so its divergence-free velocity
/// takes in the whole face's flux (adding the film's share too made the Fig. 8 preview's pool hold 190% of
/// what came in). The whole face carries more than the film supplies (the tap: 0.59 of its inflow a second
/// beyond the film's 0.73), and about half of that becomes liquid (docs/VALIDATION.md): the consistent
/// hand-over is the face's wet fraction in the projection, not yet done. No flux crosses the face to the
/// row above: a film thinner than a cell does not reach it (its thickening where the flow converges is the tangential
/// fluxes' divergence, as for a shallow-water height).
#include <cstdint>
#include <vector>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"

namespace mb {

/// The floor: the Wall side the gravity points at (axis 0/1/2 of its largest component), or none (axis
/// -1: no gravity, or that side Open).
struct FilmFloor {
  int axis = -1;
  bool low = true;  ///< the side at index 0 of axis (gravity negative along it)
};
FilmFloor filmFloor(const Vec3d& gravity, const DomainBoundary& boundary);

/// Buffers of transportWallFilm, sized to the floor (two rows), reused.
struct WallFilmWorkspace {
  std::vector<float> before;         ///< phi of the first two rows before the advection (row 0, then row 1)
  std::vector<double> f, fNew, fStart;  ///< liquid fraction of the first row: before, updated, a substep's start
  std::vector<std::uint8_t> film;    ///< 1 where the cell's fraction is transported in flux form
};

/// Copies the first two rows of phi (call before advecting phi). Does nothing for a floor of axis -1.
void snapshotWallFilm(const GridShape& g, const FilmFloor& floor, const Array3f& phi, WallFilmWorkspace& ws);

/// After phi was advected through the MAC velocity (u, v, w) over dt: the first row's film cells get the
/// flux-form fraction (module comment). A film cell is a first-row cell that is not Solid (kinds, if
/// given: CellKind per cell) whose cell above was dry (phi >= dx/2) before and after the advection and
/// whose fraction was below 1 before; faces to Solid cells and to Wall sides carry nothing, an Open side
/// takes the outflow and brings none. Where the fraction comes out above 1 the rest goes to the cell
/// above; where it is 0 the cell is dry (phi >= dx/2). Substeps keep each cell's outflow CFL below 1/2.
/// Serial (the floor is two-dimensional): the same result at any thread count. Returns the number of
/// film cells.
std::size_t transportWallFilm(const GridShape& g, const FilmFloor& floor, const DomainBoundary& boundary,
                              const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                              const Array3u8* kinds, Array3f& phi, WallFilmWorkspace& ws);

}  // namespace mb
