#pragma once
/// \file
/// A thin shell (paper section III): its level set on the finest BCS lattice points in 2D material
/// space, its red-green triangle mesh, and the embedded pieces inside phi < 0 mapped into the world.
#include <cstdint>
#include <vector>

#include "engine/core/fields.h"
#include "engine/grid/array3.h"
#include "engine/mesh/tri_mesh.h"
#include "engine/scene/scene_def.h"

namespace mb {

/// phi at every lattice point (nz = 1): point (a, b) is lattice coordinate (a, b). Mesh nodes are
/// lattice points, so phi is copied to them, never interpolated. phi never decreases.
struct ShellLevelSet {
  static constexpr const char* kName = "ShellLevelSet";
  BcsLattice lattice;
  Array3f phi;
  ShellDef def;
  void visitFields(FieldVisitor& out) { out.grid("phi", phi, FieldRole::State); }
};

/// The shell's simulation mesh and embedded boundary, rebuilt from ShellLevelSet (derived state).
struct SolidShell {
  static constexpr const char* kName = "SolidShell";
  TriMesh mesh;
  std::vector<float> temperature, reaction;  ///< per node
  EmbeddedShell shell;                       ///< inside pieces and boundary curves, material space
  std::vector<Vec3f> shellWorld;             ///< shell vertices in the world
  std::vector<Vec3f> nodeWorld, velocity;    ///< cloth: node world positions and velocities (else empty)
  double area = 0;                           ///< m^2 of material left (inside phi < 0)
  std::uint64_t version = 0;                 ///< bumped whenever `mesh` is rebuilt
};

}  // namespace mb
