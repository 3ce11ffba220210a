#pragma once
/// \file
/// The motion of the solids and shells that move (paper section V; issue 5): what a resumed run needs
/// to continue bit for bit. The elastic bodies, rigid bodies and cloth that the dynamics systems step
/// are rebuilt from these and from the meshes (systems/dynamics.cpp); only this is State.
#include <cstdint>
#include <vector>

#include "engine/core/fields.h"

namespace mb {

/// A deformable or rigid solid's motion. Deformable: world position and velocity of every node of its
/// SolidMesh (x, y, z per node, in node order; carried to a new mesh by the node transfer when the
/// solid melts) and each element's rotation of the last step (w, x, y, z per tetrahedron: the warm
/// start of the polar decomposition, so a resumed step starts where the uninterrupted one did).
/// Rigid: one body, `rigid` = centre of mass x (3), orientation q (w, x, y, z), velocity v (3), angular
/// velocity omega (3) and the material-space centre of mass c (3) that x is the image of: a material
/// point p is at x + R(q) (p - c).
struct SolidMotion {
  static constexpr const char* kName = "SolidMotion";
  std::vector<double> x, v;
  std::vector<double> rotation;
  std::vector<double> rigid;
  void visitFields(FieldVisitor& out) {
    out.values("x", x, FieldRole::State);
    out.values("v", v, FieldRole::State);
    out.values("rotation", rotation, FieldRole::State);
    out.values("rigid", rigid, FieldRole::State);
  }
};

/// A cloth shell's motion: world position and velocity of every node of its SolidShell mesh (x, y, z
/// per node), the last implicit solve's velocity change (the warm start of the next one) and the
/// lattice key of every node, which tells after a load whether the rebuilt mesh is the one these
/// arrays belong to.
struct ShellMotion {
  static constexpr const char* kName = "ShellMotion";
  std::vector<double> x, v, dv;
  std::vector<std::int64_t> nodeKeys;
  void visitFields(FieldVisitor& out) {
    out.values("x", x, FieldRole::State);
    out.values("v", v, FieldRole::State);
    out.values("dv", dv, FieldRole::State);
    out.values("node_keys", nodeKeys, FieldRole::State);
  }
};

}  // namespace mb
