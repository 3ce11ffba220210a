#pragma once
/// \file
/// Differential geometry of a cell-centred level set: unit normals n = grad phi / |grad phi| and mean
/// curvature kappa = div n (Osher & Fedkiw eq. 1.8), positive where the inside is convex (2/R on a sphere
/// of radius R with phi < 0 inside). Second-order central differences, one-sided on the domain boundary.
#include <algorithm>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"

namespace mb {

/// kappa at cell (i,j,k) from central differences (19-point stencil; one-sided second order on the boundary):
/// kappa = (phi_x^2 (phi_yy + phi_zz) + phi_y^2 (phi_xx + phi_zz) + phi_z^2 (phi_xx + phi_yy)
///          - 2 phi_x phi_y phi_xy - 2 phi_x phi_z phi_xz - 2 phi_y phi_z phi_yz) / |grad phi|^3,
/// the expansion of div(grad phi / |grad phi|) (Osher & Fedkiw eq. 1.8). Axes of width 1 contribute
/// nothing. 0 where |grad phi| vanishes. Not clamped.
double levelSetCurvature(const Array3f& phi, double dx, int i, int j, int k);

/// Unit normals of phi at every cell into (nx, ny, nz), resized to phi's shape if needed; zero where the
/// gradient vanishes. Parallel over z-slabs.
void computeNormals(const Array3f& phi, double dx, Array3f& nx, Array3f& ny, Array3f& nz);

/// Curvature of phi at every cell into kappa (resized if needed), clamped to +-maxCurvature; the usual
/// choice, 1/dx, is the largest curvature the grid can represent (a sphere of one cell's radius).
/// maxCurvature <= 0 means 1/dx. Parallel over z-slabs.
void computeCurvature(const Array3f& phi, double dx, Array3f& kappa, double maxCurvature = 0);

/// Volume inside a cell-centred level set (phi < 0): the sum of H_eps(-phi) dx^3 with the smeared
/// Heaviside of half width 1.5 dx (Osher & Fedkiw 2003 eq. 1.22), exact for a plane at any sub-cell
/// position. Deterministic (fixed-block sum). The liquid volume, the fuel volume and the tests use it.
double levelSetVolume(const GridShape& g, const Array3f& phi);
/// The same over the cells whose kind in `kinds` is not `excluded` (the liquid outside the solids, whose
/// cells hold an extension of it); kinds of another shape exclude nothing.
double levelSetVolume(const GridShape& g, const Array3f& phi, const Array3u8& kinds, std::uint8_t excluded);

/// Volume inside a cell-centred level set counted cell by cell from its sub-cell crossing: each cell holds
/// clamp(1/2 - phi/dx, 0, 1) of liquid, the fraction a plane parallel to a cell face at distance phi from
/// its centre cuts off. Exact for films along a domain wall, which the smeared Heaviside overcounts (it
/// counts up to 0.18 of a cell beside a dry wall whose cells have phi just above 0, the half of its width
/// beyond the wall missing), and unbiased for interior surfaces. Skips `excluded` cells as above. The
/// liquid's volume (liquid_volume in stats.jsonl).
double cellFractionVolume(const GridShape& g, const Array3f& phi, const Array3u8& kinds, std::uint8_t excluded);

/// The liquid fraction cellFractionVolume counts for one cell: clamp(1/2 - phi/dx, 0, 1).
inline double cellFraction(double phi, double invDx) { return std::clamp(0.5 - phi * invDx, 0.0, 1.0); }

}  // namespace mb
