#pragma once
/// \file
/// Analytic shapes and triangle meshes as signed distance functions (negative inside), and CSG over them.
/// The one place where a scene's shapes become geometry: emitters, obstacles, solids, liquids and the
/// kinematic objects the solids collide with.
#include <memory>
#include <string>
#include <vector>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"

namespace mb {

enum class ShapeKind { Sphere, Box, Cylinder, Torus, Plane, Union, Intersection, Difference, Mesh };

/// A closed triangle mesh (an OBJ file) as a signed distance sampled on a cell-centred grid
/// (engine/io/mesh_to_levelset.h builds it: exact within `band` cells of the surface, +-band dx beyond),
/// read by trilinear interpolation. Shared by every copy of the shape: built once when the scene loads.
struct ShapeMesh {
  std::string file;                   ///< where it came from (for the resolved scene)
  double scale = 1.0;                 ///< applied to the file's vertices
  double voxelSize = 0.0;             ///< dx of `grid`
  int band = 0;                       ///< cells of exact distance on each side
  GridShape grid;
  Array3f phi;
  Vec3d lo = Vec3d::Zero(), hi = Vec3d::Zero();  ///< bounds of the scaled vertices
};

/// Definition of a shape. Which members apply depends on `kind`:
/// Sphere: center, radius. Box: center, halfExtents. Cylinder: center, axis, radius, halfHeight.
/// Torus: center, axis (through the hole), radius (major R), minorRadius (r). Plane: center (a point
/// on it), axis (the outward normal; inside is behind it). Union / Intersection / Difference:
/// children (Difference = first minus the rest). Mesh: `mesh` translated by center.
struct ShapeDef {
  ShapeKind kind = ShapeKind::Sphere;
  Vec3d center = Vec3d::Zero();
  Vec3d halfExtents = Vec3d::Constant(0.5);
  Vec3d axis = Vec3d::UnitY();
  double radius = 0.5;
  double minorRadius = 0.1;
  double halfHeight = 0.5;
  std::vector<ShapeDef> children;
  std::shared_ptr<const ShapeMesh> mesh;
};

/// Signed distance to the shape's surface (exact for the primitives; CSG gives the usual min/max
/// bound, exact outside unions and inside intersections).
double signedDistance(const ShapeDef& s, const Vec3d& p);

/// Axis-aligned bounds of the inside (planes are unbounded: +-infinity on the open sides).
void shapeBounds(const ShapeDef& s, Vec3d& lo, Vec3d& hi);

/// True when the shape contains (signedDistance <= 0) the centre of at least one cell of `g`. Blocks of
/// cells whose centre lies farther outside than the block's half diagonal are skipped whole, so a shape
/// that covers nothing costs about the cells near its surface, not its bounding box (a 5 m long domain
/// once cost 45M distances). Safe because signedDistance never overestimates the distance outside (see
/// the cpp: exact primitives, CSG bounds, meshes within their sampling error).
bool coversACellCentre(const ShapeDef& s, const GridShape& g);

/// Volume of the shape where it is known in closed form (primitives, not CSG or planes); < 0 otherwise.
double shapeVolume(const ShapeDef& s);

const char* shapeKindName(ShapeKind k);

}  // namespace mb
