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

/// A burning shell's reaction (paper section IX), on the same lattice points as ShellLevelSet::phi: the
/// temperature and reaction coordinate Y of the sheet at each point, which give phi = Y - Ymax. Only
/// shells with combustion have it.
struct ShellBurning {
  static constexpr const char* kName = "ShellBurning";
  Array3f temperature;             ///< K, per lattice point
  Array3f reaction;                ///< Y in [0, Ymax]; Y > 0: ignited
  /// Over the run so far: m^2 of sheet consumed by the reaction (sum of area * dY / Ymax) and m^3 of
  /// gaseous fuel sourced into the fluid.
  std::vector<double> totals{0, 0};
  std::vector<float> weight;       ///< derived: each point's area on the flammable sheet (0 off it)
  double gasRate = 0;              ///< m^3/s of gas the last reaction step released (rebuilt every substep)
  double consumedArea() const { return totals.size() == 2 ? totals[0] : 0; }
  double fuelReleased() const { return totals.size() == 2 ? totals[1] : 0; }
  void visitFields(FieldVisitor& out) {
    out.grid("temperature", temperature, FieldRole::State);
    out.grid("reaction", reaction, FieldRole::State);
    out.values("totals", totals, FieldRole::State);
  }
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
  void visitFields(FieldVisitor& out) {
    out.points("node_positions", nodeWorld, FieldRole::Transient);
    out.points("node_velocities", velocity, FieldRole::Transient);
    out.points("surface_vertices", shellWorld, FieldRole::Transient);
  }
};

}  // namespace mb
