#pragma once
/// \file
/// A solid's level set in material space (paper sections III-IV): phi on the points of the finest BCC
/// lattice (spacing lattice.unit()), stored as a sparse narrow band of 8^3 tiles (engine/mesh/
/// material_grid.h). Every node of the red-green mesh is such a lattice point, so phi moves between
/// this grid and the mesh by copying, with no interpolation. phi < 0 is solid; the solid only ever loses
/// material (phi never decreases). Beyond the band phi is only its sign, times phi.background.
#include <vector>

#include "engine/core/fields.h"
#include "engine/mesh/material_grid.h"
#include "engine/mesh/tet_mesh.h"
#include "engine/scene/scene_def.h"

namespace mb {

struct MaterialLevelSet {
  static constexpr const char* kName = "MaterialLevelSet";
  BccLattice lattice;
  MaterialGrid phi;  ///< dims = cells * unitsPerCell + 1 points per axis; point (a,b,c) is lattice coordinate (a,b,c)
  SolidDef def;      ///< melting parameters and the procedural heat source
  /// Constant-rate melting: how far phi has risen since the band was last re-swept (one value). Values
  /// within background - shift of the interface are still exact distances (see solid.cpp).
  std::vector<double> shift{0.0};
  void visitFields(FieldVisitor& out) {
    out.values("phi_tiles", phi.tileKeys, FieldRole::State);
    out.values("phi_values", phi.values, FieldRole::State);
    out.values("phi_signs", phi.tileSign, FieldRole::State);
    out.values("phi_shift", shift, FieldRole::State);
    // After a load the tiles may differ: the index follows the keys (cheap: one int per tile).
    phi.rebuildIndex();
  }
};

}  // namespace mb
