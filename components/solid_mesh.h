#pragma once
/// \file
/// A solid's simulation mesh (BCC red-green tetrahedra), its nodal data and the embedded boundary
/// surface extracted from the material level set by marching tetrahedra, placed in the world by the
/// solid's motion (components/solid_motion.h). The mesh is rebuilt by the
/// remesh system from MaterialLevelSet; what it carries from mesh to mesh is State: the nodes' lattice
/// points (so that a resumed run can check and rebuild the same mesh), temperature, reaction coordinate
/// and persistent node ids (paper section III: "surviving nodes keep their identity").
#include <cstdint>
#include <vector>

#include "engine/core/fields.h"
#include "engine/mesh/lattice_map.h"
#include "engine/mesh/marching_tets.h"
#include "engine/mesh/tet_mesh.h"

namespace mb {

struct SolidMesh {
  static constexpr const char* kName = "SolidMesh";
  TetMesh mesh;
  std::vector<Vec3f> world;          ///< node world positions (kinematic: world = material)
  std::vector<float> temperature;    ///< K, per node (State)
  std::vector<float> reaction;       ///< reaction coordinate Y per node (0 = unburnt) (State)
  /// Persistent id per node: a node that survives a remesh (same lattice point) keeps its id, a new
  /// node takes nextNodeId[0]++ (State), so a host or later dynamics can follow nodes.
  std::vector<std::int64_t> nodeId;
  std::vector<std::int64_t> nextNodeId{0};
  /// latticeKey of every node, in node order (State): after a load, tells whether `mesh` (rebuilt at
  /// construction) is the mesh the nodal arrays belong to.
  std::vector<std::int64_t> nodeKeys;
  EmbeddedSurface surface;           ///< vertices in material space; see surfaceWorld
  std::vector<Vec3f> surfaceWorld;   ///< surface vertices carried by the mesh into world space
  std::vector<Vec3f> velocity;       ///< node world velocities (m/s; empty for a kinematic solid)
  double volume = 0;                 ///< m^3 enclosed by the embedded surface
  /// Bumped whenever `mesh` is rebuilt, so the dynamics systems know when to rebuild their bodies.
  std::uint64_t version = 0;

  /// True when `mesh` is not the mesh of the nodal arrays (after loading a checkpoint).
  bool stale() const {
    if (nodeKeys.size() != mesh.nodeCount()) return true;
    for (std::size_t i = 0; i < nodeKeys.size(); ++i)
      if (nodeKeys[i] != std::int64_t(latticeKey(mesh.nodeLattice[i]))) return true;
    return false;
  }
  void visitFields(FieldVisitor& out) {
    out.values("node_keys", nodeKeys, FieldRole::State);
    out.values("node_id", nodeId, FieldRole::State);
    out.values("next_node_id", nextNodeId, FieldRole::State);
    out.values("temperature", temperature, FieldRole::State);
    out.values("reaction", reaction, FieldRole::State);
    out.points("node_positions", world, FieldRole::Transient);
    out.points("node_velocities", velocity, FieldRole::Transient);
    out.points("surface_vertices", surfaceWorld, FieldRole::Transient);
  }
};

}  // namespace mb
