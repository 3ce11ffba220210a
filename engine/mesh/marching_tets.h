#pragma once
/// \file
/// Marching tetrahedra on a red-green tetrahedral mesh (Losasso et al. 2006, section IV; the embedded
/// boundary of Molino et al. 2004, "A virtual node algorithm", [16] in the paper). The surface is the
/// zero isocontour of the nodal phi, linear in each tetrahedron. Vertices sit on mesh edges whose end
/// points have opposite signs (inside: phi < 0) and are shared by every tetrahedron around that edge,
/// so on a conforming mesh whose boundary faces are all outside the surface is closed: every edge is
/// in exactly two triangles. Triangles are oriented with outward normals (towards phi > 0).
#include <array>
#include <vector>

#include "engine/grid/grid.h"
#include "engine/mesh/tet_mesh.h"

namespace mb {

/// The embedded boundary of a tetrahedral mesh. Each vertex keeps its mesh edge and the weight along
/// it, plus one element containing it and its barycentric weights there, so that its world position
/// (and any nodal quantity) follows the simulation mesh: x = (1 - t) x[a] + t x[b].
struct EmbeddedSurface {
  std::vector<Vec3f> vertices;                 ///< material positions
  std::vector<std::array<int, 3>> triangles;   ///< counter-clockwise seen from outside
  std::vector<std::array<int, 2>> vertexEdge;  ///< mesh nodes a < b
  std::vector<float> vertexT;                  ///< weight of b
  std::vector<int> vertexElement;              ///< a tetrahedron that contains the vertex
  std::vector<std::array<float, 4>> vertexBary;///< weights of vertexElement's four nodes
  std::vector<int> triangleElement;            ///< the tetrahedron each triangle lies in
};

/// Extracts the zero isocontour of `phi` (one value per mesh node; usually mesh.nodePhi).
EmbeddedSurface marchingTetrahedra(const TetMesh& mesh, const std::vector<float>& phi);

/// Interpolates nodal values to the surface vertices (world positions, temperature, ...).
template <class T>
std::vector<T> interpolateToSurface(const EmbeddedSurface& s, const std::vector<T>& nodal) {
  std::vector<T> out(s.vertices.size());
  for (std::size_t i = 0; i < out.size(); ++i) {
    const float t = s.vertexT[i];
    out[i] = nodal[s.vertexEdge[i][0]] * (1.0f - t) + nodal[s.vertexEdge[i][1]] * t;
  }
  return out;
}

/// Volume of the part of a tetrahedron where the linear interpolant of the nodal phi is negative (the
/// embedded material of an element): 0 or the whole volume when phi has one sign, else the corner tet
/// (one node on the other side) or the prism between the two pairs, split into three tets.
double tetInsideVolume(const std::array<Vec3d, 4>& x, const std::array<double, 4>& phi);

/// Volume enclosed by a closed, outward-oriented triangle surface (divergence theorem), in double.
double enclosedVolume(const std::vector<Vec3f>& vertices, const std::vector<std::array<int, 3>>& triangles);

}  // namespace mb
