#pragma once
/// \file
/// Solids: entities built from the scene's solids (BCC lattice, material level set, mesh) and their
/// systems, the material-space level-set evolution and the remesh (paper sections III-IV).
#include <cstdint>
#include <vector>

#include "engine/core/schedule.h"
#include "engine/core/world.h"
#include "engine/dynamics/kinematic.h"
#include "engine/grid/grid.h"
#include "engine/mesh/node_transfer.h"
#include "engine/scene/scene_def.h"

namespace mb {

/// One entity per solid, named after it, with MaterialLevelSet and SolidMesh (meshed once here).
void createSolidEntities(World& world, const SceneDef& scene);
/// Registers solid_level_set (evolution of phi in material space) then remesh.
void registerSolidSystems(Schedule& schedule, const SceneDef& scene);

/// One entity per shell, named after it, with ShellLevelSet and SolidShell (meshed once here).
void createShellEntities(World& world, const SceneDef& scene);
/// Registers shell_level_set then shell_remesh.
void registerShellSystems(Schedule& schedule, const SceneDef& scene);

/// Carries a solid's nodal temperature and reaction coordinate from its old mesh to the new one after
/// a remesh (survivors copy, new nodes interpolate along their parent edge); nodes with no source, or
/// every node of a first mesh, take `initialTemperature` and Y = 0. Mesh is TetMesh or TriMesh. With `ids`
/// (and its counter `nextId`), persistent node ids too: survivors keep theirs, new nodes take nextId,
/// nextId + 1, ... in node order (engine/mesh/node_transfer.h, assignNodeIds).
/// With `transfer`, the transfer itself is returned too (left empty for a first mesh), so that a moving
/// solid's positions and velocities follow the same weights.
template <class Mesh>
void transferNodalData(const Mesh& from, const Mesh& to, float initialTemperature, std::vector<float>& temperature,
                       std::vector<float>& reaction, std::vector<std::int64_t>* ids = nullptr,
                       std::int64_t* nextId = nullptr, NodeTransfer* transfer = nullptr) {
  if (transfer) *transfer = NodeTransfer{};
  if (from.nodeLattice.empty()) {
    temperature.assign(to.nodeCount(), initialTemperature);
    reaction.assign(to.nodeCount(), 0.0f);
    if (ids) {
      ids->resize(to.nodeCount());
      for (std::size_t i = 0; i < to.nodeCount(); ++i) (*ids)[i] = (*nextId)++;
    }
    return;
  }
  const NodeTransfer tr = makeNodeTransfer(from, to);
  std::vector<float> t, y;
  applyNodeTransfer(tr, temperature, t);
  applyNodeTransfer(tr, reaction, y);
  for (std::size_t i = 0; i < to.nodeCount(); ++i)
    if (!tr.resolved[i]) { t[i] = initialTemperature; y[i] = 0.0f; }
  temperature = std::move(t);
  reaction = std::move(y);
  if (ids) {
    std::vector<std::int64_t> next;
    assignNodeIds(tr, *ids, *nextId, next);
    *ids = std::move(next);
  }
  if (transfer) *transfer = tr;
}

/// Carries flattened (x, y, z per node) world positions and velocities through a transfer. Nodes the
/// transfer cannot resolve take their material position moved by the mean displacement of the resolved
/// nodes and the mean velocity (a remesh of a shrinking solid leaves none in practice).
void transferMotion(const NodeTransfer& tr, const std::vector<Vec3d>& newMaterial, std::vector<double>& x,
                    std::vector<double>& v);

/// The scene's kinematic objects as the dynamics and the fluid's boundary see them.
std::vector<KinematicObject> kinematicObjects(const SceneDef& scene);

/// Places a moving solid's SolidMesh (node world positions and velocities, embedded surface, volume) where
/// its SolidMotion says: what the dynamics leave after a step, redone from the State alone (after a
/// checkpoint load, or by a system that runs before the dynamics).
void placeSolidFromMotion(World& world, Entity e);
/// The same for a cloth shell's SolidShell (node world positions and velocities, the embedded sheet) from
/// its ShellMotion.
void placeShellFromMotion(World& world, Entity e);

/// One entity per moving solid or shell gets its SolidMotion / ShellMotion (initial positions and
/// velocities), from the definitions their level sets carry; call after createSolidEntities and
/// createShellEntities.
void createDynamicsEntities(World& world);
/// Registers solid_dynamics (deformable and rigid solids against the kinematic objects and each other)
/// and cloth_dynamics (cloth shells), where the scene has them.
void registerDynamicsSystems(Schedule& schedule, const SceneDef& scene);

}  // namespace mb
