#pragma once
/// \file
/// Advection of grid fields through a MAC velocity: semi-Lagrangian with an RK2 (midpoint) backtrace
/// (Stam 1999; Fedkiw, Stam, Jensen 2001) and MacCormack with the extrema limiter of Selle, Fedkiw, Kim,
/// Liu, Rossignac 2008 ("An unconditionally stable MacCormack method").
#include <cstdint>
#include <span>

#include <cstdint>
#include <vector>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"
#include "engine/solve/poisson.h"

namespace mb {

/// The advection scheme of a field.
enum class AdvectionScheme : std::uint8_t {
  SemiLagrangian,  ///< first order, unconditionally stable, dissipative
  MacCormack,      ///< second order in smooth regions; twice the cost; limited so it makes no new extrema
};

/// Where the samples of an advected array sit inside their cell, in cells per axis: 0.5 for
/// cell-centred arrays, 0 for node arrays, (0, .5, .5) for x-faces etc. (see engine/grid/interpolate.h).
struct SampleOffset {
  float x = 0.5f, y = 0.5f, z = 0.5f;
};

/// RK2 midpoint trace of the point X (cell-index units) through the MAC velocity over time `dt`
/// (negative dt traces backward): X + dt u(X + dt/2 u(X)). dtOverDx = dt / dx converts m/s to cells.
/// Velocity samples are clamped to the faces' box, i.e. the field is extended with zero gradient.
Vec3f traceMac(const Array3f& u, const Array3f& v, const Array3f& w, float dtOverDx, const Vec3f& X);

/// Advects any grid array q (cell-centred, node or face samples, per `offset`) through the MAC velocity
/// (u, v, w) over dt, writing out (resized to q's shape if needed). The departure point of each sample
/// comes from an RK2 midpoint backtrace.
///
/// Boundary rule: a departure point outside the domain box [origin, origin + size] takes `outsideValue`
/// (the ambient value flowing in through an open side); a point inside the domain but beyond the
/// outermost samples (e.g. within half a cell of a wall for cell-centred q) is clamped into the sample
/// box, i.e. q is extended with zero gradient. For MacCormack, the reverse (forward-in-time) trace that
/// leaves the domain gets no correction (the semi-Lagrangian value is used).
///
/// MacCormack: qhat = SL(q) (kept in `scratch`), qback = SL^-1(qhat),
/// out = qhat + (q - qback)/2, clamped to the min/max of the 8 q values of the forward SL stencil.
/// No allocation once out/scratch have q's shape; parallel over z-slabs; bit-identical at any
/// thread count. `scratch` is unused by SemiLagrangian. q must not alias out or scratch.
void advectField(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                 AdvectionScheme scheme, SampleOffset offset, const Array3f& q, Array3f& out,
                 Array3f& scratch, float outsideValue);

/// advectField for a cell-centred scalar (density, temperature, reaction coordinate, level sets).
void advectScalar(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                  AdvectionScheme scheme, const Array3f& q, Array3f& out, Array3f& scratch, float outsideValue);

/// One cell-centred field of advectCellScalars.
struct CellScalarField {
  const Array3f* q = nullptr;  ///< the field at time n (the grid's cell shape)
  Array3f* out = nullptr;      ///< receives the advected field (resized if needed); must not alias q
  Array3f* scratch = nullptr;  ///< MacCormack's forward semi-Lagrangian value (resized); unused by SL
  float outsideValue = 0.f;    ///< value entering through an open side (see advectField)
};

/// Cell-sized buffers of the departure points that the fields of advectCellScalars share (MacCormack).
struct DeparturePoints {
  Array3f x, y, z;  ///< RK2 backtrace end points in cell-index units, per cell
};

/// Advects several cell-centred scalars through the same MAC velocity over the same dt, tracing every
/// departure point (and, for MacCormack, every forward point) once for all of them: the RK2 backtrace's
/// two MAC velocity samples cost several times one scalar sample, so k fields cost far less than k calls
/// of advectScalar. Each out is bit-identical to advectScalar(q, out, scratch, outsideValue) of its field.
/// MacCormack keeps the departure points of its first pass in `departure` (resized to the cells once)
/// instead of tracing them again in the second; SemiLagrangian does not touch it. No allocation once the
/// buffers are sized; parallel over z-slabs; bit-identical at any thread count.
void advectCellScalars(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                       AdvectionScheme scheme, std::span<const CellScalarField> fields, DeparturePoints& departure);

/// Thin shells in the advection (the visibility tests of Guendelman, Selle, Losasso, Fedkiw 2005): the
/// projection closes the faces a shell crosses, but an interpolation stencil still reaches across it, and
/// over many steps smoke leaks through an unbroken sheet (5% above a closed sheet in 2 s, measured). The
/// cells within `reach` cells (box distance) of a cell with a closed face (weight 0 in `closed`, the
/// projection's FaceWeights layout) are collected here, in increasing order, so that
/// advectCellScalarsVisible() can redo them. Parallel passes over the grid (the cells beside a closed face,
/// then dilateMaskBox); `mask` and `scratch` are cell masks the caller keeps between calls.
void cellsNearClosedFaces(const GridShape& g, const FaceWeights& closed, int reach, std::vector<std::uint32_t>& cells,
                          std::vector<std::uint8_t>& mask, std::vector<std::uint8_t>& scratch);

/// The `reach` of cellsNearClosedFaces for one advection through (u, v, w) over dt: a backtrace moves at
/// most max |velocity component| dt / dx cells along each axis, and its trilinear stencil and MacCormack's
/// forward trace one more each. From the velocity itself, not from the scene's CFL number, which only
/// bounds it from above when the CFL condition sets dt (a max_dt, a flame speed or a fixed step give less).
int visibilityReach(const Array3f& u, const Array3f& v, const Array3f& w, double dt, double dx);

/// Semi-Lagrangian advection with visibility at the given cells, over the already advected `out` of each
/// field: the RK2 departure point X of each cell; when X lies in a cell that the cell cannot reach through
/// open faces (by an axis-ordered walk), the cell keeps its value q (nothing crosses the shell); otherwise
/// the trilinear stencil at X keeps only the stencil cells that X's cell reaches through open faces within
/// the 2x2x2 block, with their weights renormalized. First order at those cells (MacCormack's correction is
/// dropped there). Parallel over the cells, deterministic.
void advectCellScalarsVisible(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                              const FaceWeights& closed, const std::vector<std::uint32_t>& cells,
                              std::span<const CellScalarField> fields);

/// Self-advection of a node-sampled vector field (the node velocity of the paper's section VIII):
/// out(X) = n(X - dt n(X - dt/2 n(X))), an RK2 midpoint backtrace through the node field itself, one
/// trilinear stencil serving all three components. Node arrays are (nx+1, ny+1, nz+1) for the cell grid g;
/// departure points are clamped into the node box (zero-gradient extension at open sides).
/// MacCormack (Selle et al. 2008) limits each component to its stencil's min/max; it needs (bu, bv, bw),
/// node-sized, as scratch: they keep the backtraces between the passes, and end up holding the
/// semi-Lagrangian values (the arrays are swapped with out). No allocation once sized; parallel over
/// z-slabs; bit-identical at any thread count.
void advectNodeVectorField(const GridShape& g, double dt, AdvectionScheme scheme, const Array3f& nu,
                           const Array3f& nv, const Array3f& nw, Array3f& ou, Array3f& ov, Array3f& ow,
                           Array3f& bu, Array3f& bv, Array3f& bw);

}  // namespace mb
