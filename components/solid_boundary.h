#pragma once
/// \file
/// The solids as the fluid sees them this substep (paper section VIII): the fluid's cell kinds with every
/// cell that a solid covers made Solid, and the solids' effective velocity on the MAC faces. Rebuilt every
/// substep by the rasterize_solids system from each solid's embedded surface where the dynamics left it
/// (so derived, not State); read by the projection (Neumann faces at the solid's velocity).
#include <cstdint>
#include <vector>

#include "engine/core/fields.h"
#include "engine/grid/array3.h"
#include "engine/solve/poisson.h"

namespace mb {

struct SolidBoundary {
  static constexpr const char* kName = "SolidBoundary";
  /// CellKind per cell: FluidDomain::cellKind (walls of static obstacles) plus the cells whose centre
  /// lies inside a solid's embedded surface or a kinematic object. Every other cell keeps its kind.
  Array3u8 cellKind;
  /// Velocity of the solid on faces (m/s, the MAC layouts of MacVelocity): on faces next to a covered
  /// cell, the mean of the covering solids' velocities at the adjacent covered cell centres (the
  /// solid's motion over the substep the dynamics just took: its effective velocity); 0 elsewhere.
  Array3f u, v, w;
  /// Which solid covers each cell: 0 none (or a static obstacle); else 1 + the solid's index among the
  /// World's SolidMesh owners, then 1 + that count + the kinematic object's index. Derived with cellKind.
  std::vector<std::uint16_t> owner;
  std::size_t solidCells = 0;  ///< cells covered by solids and kinematic objects (not static obstacles)
  /// Thin shells fill no cell but close the faces their triangles cross (weight 0; their velocity in
  /// u, v, w is the shell's there). Allocated (all 1 elsewhere) only when the scene has shells.
  FaceWeights faces;
  std::size_t closedFaces = 0;
  void visitFields(FieldVisitor& out) {
    out.grid("u", u, FieldRole::Transient);
    out.grid("v", v, FieldRole::Transient);
    out.grid("w", w, FieldRole::Transient);
  }
};

}  // namespace mb
