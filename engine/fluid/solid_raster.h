#pragma once
/// \file
/// Solids on the fluid's MAC grid (paper section VIII; Guendelman, Selle, Losasso, Fedkiw 2005): which
/// cells a closed surface covers, which faces a thin sheet crosses, and where. Both come from the same
/// primitive, the crossings of the grid's cell-centre lines with triangles: a cell is inside a closed
/// surface when the winding number of the crossings before its centre, along its x line, is not zero; an
/// a-face (between the centres of cells i-1 and i along axis a) is crossed by a sheet when a crossing of
/// that segment's line lies between the two centres. Working from the embedded surface (not the mesh
/// nodes) is what the paper asks for: the mesh reaches beyond the boundary by up to an element.
///
/// Each line is sampled a tiny irrational fraction of dx off the true cell-centre line, so a line meets a
/// watertight mesh's shared edges and vertices with probability zero, and every crossing is counted once
/// (the lattice-aligned meshes of the solids put vertices exactly on cell-centre lines otherwise).
/// The results are sorted and do not depend on the thread count.
#include <array>
#include <cstdint>
#include <vector>

#include "engine/grid/grid.h"

namespace mb {

/// One crossing of a cell-centre line with a triangle: the line (the two other cell indices, b + n_b c,
/// with b = (axis + 1) % 3, c = (axis + 2) % 3), the world coordinate along the axis, the sign of the
/// triangle's normal along the axis, the triangle and its barycentric coordinates at the crossing.
struct LineCrossing {
  std::uint32_t line = 0;
  double s = 0.0;
  std::int8_t sign = 0;
  std::uint32_t triangle = 0;
  std::array<float, 3> bary{};
};

/// Every crossing of the cell-centre lines along `axis` (0, 1, 2) with the triangles, sorted by line,
/// then coordinate, then triangle. `out` is overwritten (its capacity reused).
void lineCrossings(const GridShape& g, int axis, const std::vector<Vec3f>& vertices,
                   const std::vector<std::array<int, 3>>& triangles, std::vector<LineCrossing>& out);

/// The cells whose centre lies inside the closed surface (non-zero winding number along x), as linear
/// cell indices (i + nx (j + ny k)) in increasing order, appended to `cells`. `scratch` holds the
/// crossings (reused across calls).
void insideCells(const GridShape& g, const std::vector<Vec3f>& vertices, const std::vector<std::array<int, 3>>& triangles,
                 std::vector<std::uint32_t>& cells, std::vector<LineCrossing>& scratch);

/// A MAC face crossed by a sheet: its linear index in its axis' face array (u: (nx+1,ny,nz), ...), the
/// triangle and the barycentric coordinates of the crossing.
struct FaceHit {
  std::size_t face = 0;
  std::uint32_t triangle = 0;
  std::array<float, 3> bary{};
};

/// The interior a-faces (1 <= i_a <= n_a - 1) whose segment between the two adjacent cell centres crosses
/// a triangle, in increasing face order; a face crossed twice is listed once (its first crossing).
/// Faces on the domain sides are left out: walls and open sides already set them.
void crossedFaces(const GridShape& g, int axis, const std::vector<Vec3f>& vertices,
                  const std::vector<std::array<int, 3>>& triangles, std::vector<FaceHit>& out,
                  std::vector<LineCrossing>& scratch);

/// Barycentric coordinates of p in tetrahedron (a, b, c, d); false for a degenerate one.
bool tetBarycentric(const Vec3d& a, const Vec3d& b, const Vec3d& c, const Vec3d& d, const Vec3d& p,
                    std::array<double, 4>& w);

}  // namespace mb
