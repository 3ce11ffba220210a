#pragma once
/// \file
/// Constant extension of a cell field across a level set's interface along the normal: the unknown side
/// gets q with n . grad q = 0, so each cell holds (to first order; exactly for planes and linear q) the
/// value of q at its closest point on the interface. Used for the ghost values of the liquid velocity,
/// the temperature of a melting solid seen from the fluid, and any other field that lives on one side.
#include <cstdint>
#include <utility>
#include <vector>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"

namespace mb {

/// Which side of the interface holds the valid values of the field.
enum class KnownSide : std::uint8_t {
  Inside,   ///< phi <= 0 is known, the field is extended into phi > 0
  Outside,  ///< phi > 0 is known, the field is extended into phi <= 0
};

/// Buffers of extrapolateField, reused across calls.
struct ExtrapolationWorkspace {
  std::vector<std::pair<float, std::uint32_t>> order;  ///< unknown band cells sorted by distance
  Array3u8 done;                                       ///< 1 for known and already extended cells
};

/// Extends q from the known side of phi (cell-centred, world units, a distance near the interface) into
/// the cells of the other side with |phi| <= bandCells dx; cells beyond the band are left unchanged.
///
/// Method: the upwind discretization of n . grad q = 0 with n ~ grad phi, solved in one pass in order of
/// increasing |phi| (the upwind neighbours always come first: Adalsteinsson & Sethian 1999's fast-marching
/// extension, with the order taken from the given phi instead of a marching front). For each axis the
/// neighbour of smaller |phi| contributes with weight (|phi_c| - |phi_nb|) / h^2, h its distance. When that
/// neighbour is on the known side, the sample is moved to the interface crossing on that edge (at the
/// linear zero of phi) with q linearly extrapolated there from the two known cells behind it, so a linear
/// q on a planar interface is extended exactly to its value at the closest point. The sort is serial
/// (deterministic ties by cell index); the rest is cheap. q must have phi's shape (else nothing is done).
/// Returns the number of cells written.
std::size_t extrapolateField(const GridShape& g, const Array3f& phi, KnownSide known, int bandCells, Array3f& q,
                             ExtrapolationWorkspace& ws);

/// Buffers of extrapolateMacVelocity, reused across calls: phi at the faces of each axis, the known masks.
struct MacExtrapolationWorkspace {
  Array3f facePhi[3];
  Array3u8 done[3];
  std::vector<std::pair<float, std::uint32_t>> order;
};

/// Extends the MAC face velocities u (nx+1,ny,nz), v (nx,ny+1,nz), w (nx,ny,nz+1) of a liquid (phi < 0,
/// cell-centred, world units, a distance near the surface) into the air, for velocity advection and the
/// next step's forces (as in Enright, Marschner, Fedkiw 2002: the liquid velocity is extrapolated across
/// the interface by constant extension along the normal). A face is known when it touches a liquid
/// cell (the faces the projection made divergence free); every other face whose phi, sampled at the face
/// (mean of its two cells; the one cell on a domain side), is at most bandCells dx gets the extension of
/// its own component, by the same upwind fast-marching discretization of n . grad q = 0 as
/// extrapolateField() (the face grid of each axis is its own sample grid, the order from the face phi).
/// A linear velocity whose gradient is tangent to a planar surface is extended exactly; for a surface
/// normal to an axis, any linear velocity takes its value at the closest surface point. Faces of Solid cells
/// or Wall sides are not special here: a caller re-imposes them (the next projection does). Faces beyond
/// the band keep their values. A component of the wrong shape is skipped. Returns the faces written.
std::size_t extrapolateMacVelocity(const GridShape& g, const Array3f& phi, int bandCells, Array3f& u, Array3f& v,
                                   Array3f& w, MacExtrapolationWorkspace& ws);


/// Buffers of extendIntoCells, reused across calls.
struct CellExtensionWorkspace {
  std::vector<std::uint32_t> layer, next;  ///< the cells of the current and the next layer, in index order
  std::vector<float> values;               ///< the current layer's new values
  Array3u8 state;                          ///< 0 target not reached yet, 1 known, 2 in the next layer
};

/// Gives the cells whose kind is `target` values extended from the other cells, layer by layer: first the
/// target cells with a face neighbour outside the target, then theirs, and so on through every target cell
/// that a path of target cells connects to a known one (any others keep their value). Each cell takes the
/// mean over its face neighbours known before its layer of the linear extrapolation along that axis (from
/// the neighbour and the known cell beyond it; the neighbour's value alone where that one is not known),
/// clamped to +-limit. Any linear field is continued exactly: a level set stays a distance across the
/// region (its gradient does not vanish at the region's wall, which upwind advection stencils reaching
/// into it would see), a planar surface continues straight through it, so a liquid surface meets a solid
/// wall at right angles, and a cell that leaves the region next to the liquid holds liquid. Deterministic:
/// the layers are built in cell order and each layer's values read only earlier layers. Returns the number
/// of cells written. A cell where `constantCells` (optional, the grid's shape) is nonzero takes the plain
/// mean of its known neighbours instead: a constant extension, no gradient across the wall, so the wall
/// layer holds what lies beside it (the liquid's level set in a moving solid: see liquid_in_solids).
std::size_t extendIntoCells(const GridShape& g, const Array3u8& kinds, std::uint8_t target, float limit, Array3f& q,
                            CellExtensionWorkspace& ws, const Array3u8* constantCells = nullptr);

}  // namespace mb
