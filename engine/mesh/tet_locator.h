#pragma once
/// \file
/// Point location in a red-green tetrahedral mesh, in material (lattice) coordinates: which element
/// holds a material point, and its barycentric weights there. Embedded points (the surface vertices,
/// the melt particles of paper section VI) follow the mesh through those weights. A point just outside
/// the kept elements (the mesh drops elements with no node inside the solid) takes the element it is
/// least outside of, whose weights then extend its affine map a little beyond it.
#include <array>
#include <cstdint>
#include <vector>

#include "engine/grid/grid.h"
#include "engine/mesh/tet_mesh.h"

namespace mb {

/// Elements binned by the lattice cubes (of `binUnits` lattice units) their bounding boxes overlap.
class TetLocator {
 public:
  /// Bins every element of `mesh` (kept by reference: it must outlive the locator and not change).
  void build(const TetMesh& mesh, int binUnits = 8);

  struct Hit {
    int element = -1;                 ///< -1 when no element lies within `searchBins` bins
    std::array<double, 4> weights{};  ///< barycentric, summing to 1; all >= 0 inside the element
  };
  /// The lowest-numbered element containing lattice point q (real lattice coordinates); when none does,
  /// the element in the surrounding bins (up to `searchBins` away) whose smallest weight is largest.
  Hit locate(const Vec3d& q, int searchBins = 2) const;

  const TetMesh* mesh() const { return mesh_; }

 private:
  const TetMesh* mesh_ = nullptr;
  int binUnits_ = 8;
  Vec3i lo_ = Vec3i::Zero(), bins_ = Vec3i::Zero();
  std::vector<int> offset_, list_;  ///< CSR: elements of bin b are list_[offset_[b] .. offset_[b+1])
  std::vector<Eigen::Matrix3d> inverse_;  ///< per element: inverse of [x1-x0, x2-x0, x3-x0] (lattice units)
};

}  // namespace mb
