#pragma once
/// \file
/// Solids: entities built from the scene's solids (BCC lattice, material level set, mesh) and their
/// systems, the material-space level-set evolution and the remesh (paper sections III-IV).
#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

#include "engine/core/schedule.h"
#include "engine/core/world.h"
#include "engine/dynamics/kinematic.h"
#include "engine/grid/grid.h"
#include "engine/mesh/node_transfer.h"
#include "engine/particles/removed_particles.h"
#include "engine/scene/scene_def.h"

namespace mb {

/// One entity per solid, named after it, with MaterialLevelSet and SolidMesh (meshed once here).
void createSolidEntities(World& world, const SceneDef& scene);
/// Registers solid_level_set (evolution of phi in material space), melt_release (when a solid melts into
/// the liquid, whose spray lives on `fluid`), then remesh.
void registerSolidSystems(Schedule& schedule, const SceneDef& scene, Entity fluid);

/// Adds MeltParticles, seeded inside the solid (paper section VI), to every solid that melts into liquid
/// when the scene's liquid has particles. Call after createSolidEntities.
void createMeltEntities(World& world, const SceneDef& scene);
/// Where a solid's melting front passed in the last solid_level_set, for its latent heat (SolidDef::latentHeat
/// > 0): every lattice point whose solid fraction clamp(1/2 - phi/unit, 0, 1) changed, its new phi and the
/// volume it lost, (f_old - f_new) unit^3 (m^3; negative where the front came back by a reinitialisation).
struct MeltedPoints {
  std::vector<Vec3i> point;
  std::vector<float> phi;
  std::vector<double> volume;
  void clear() { point.clear(); phi.clear(); volume.clear(); }
};
/// melt_release: the melt particles the material level set has passed leave their solid and join the
/// liquid's spray (SprayParticles on `fluid`) at the world position and velocity of their embedded point;
/// and the solids with latent heat take it from the fluid where their front passed (`melted`, per solid,
/// filled by solid_level_set).
SystemDesc makeMeltReleaseSystem(const SceneDef& scene, Entity fluid, std::shared_ptr<std::vector<MeltedPoints>> melted);
/// solid_heat: every solid with heat_transfer_rate or thermal_diffusivity > 0 warms from the fluid's
/// Temperature around it and by conduction through its mesh (engine/mesh/tet_heat.h).
/// `meshAfterLoad(ls, sm, s)` brings solid s's mesh up to its loaded level set (after a checkpoint load): the heat
/// runs first in the substep, before solid_level_set would.
struct SolidMesh;
struct MaterialLevelSet;
SystemDesc makeSolidHeatSystem(const SceneDef& scene, Entity fluid,
                               std::function<void(const MaterialLevelSet&, SolidMesh&, std::size_t)> meshAfterLoad);

struct MaterialGrid;
/// The material point one fluid cell (dx) outside a solid's surface seen from material point X near lattice
/// point l, where the level set is phiX: X moved along the level set's outward normal at l (central
/// differences) by dx - phiX. Where a solid's node reads the fluid's temperature (solid_heat) and where its
/// melt takes its latent heat (melt_release).
Vec3d materialPointOneCellOut(const MaterialGrid& phi, const Vec3i& l, const Vec3d& X, double phiX, double dx);

struct SolidMotion;
class TetLocator;
struct ClothDef;
struct TriMesh;
/// The nodes a cloth's pins hold (1 in `pinned`, sized to the mesh's nodes): those within pinRadius of
/// each pin's material point, or the nearest one, while material (phi <= 0) is there to hold.
void pinNodes(const ClothDef& c, const TriMesh& mesh, std::vector<std::uint8_t>& pinned);
struct RigidSdf;
/// A rigid solid's signed distance in material space (engine/dynamics/rigid.h): its analytic shape while
/// it cannot melt, else its material level set on the lattice.
RigidSdf rigidSdf(const MaterialLevelSet& ls);
/// A rigid solid's placement from SolidMotion::rigid (x, q, v, omega, c; see components/solid_motion.h).
SolidPlacement rigidPlacement(const std::vector<double>& rigid);
/// World position of node i of a solid's mesh from its State: a rigid body's map, a deformable solid's
/// node position, a kinematic solid's material position (also before the dynamics made its motion).
Vec3d solidNodeWorld(const SolidMesh& sm, const SolidMotion* motion, std::size_t i);
/// World position x and velocity v of material point X of a solid, as an embedded point of its mesh:
/// a rigid body's map; a deformable solid's element (located by `locator`, built on sm.mesh) and its
/// nodes' motion; a kinematic solid's identity, at rest.
void embeddedPointInWorld(const SolidMesh& sm, const SolidMotion* motion, const TetLocator& locator,
                          const BccLattice& lattice, const Vec3d& X, Vec3d& x, Vec3d& v);

/// One entity per shell, named after it, with ShellLevelSet and SolidShell (meshed once here).
void createShellEntities(World& world, const SceneDef& scene);
/// Registers shell_level_set, shell_remesh, then shell_burn (when a shell has combustion; it reads the
/// air of `fluid`).
void registerShellSystems(Schedule& schedule, const SceneDef& scene, Entity fluid);

/// World position of a sheet's material point (x, y) from its centre, on the plane the sheet was placed
/// on (where a sheet that does not move stays, and where cloth starts).
Vec3d shellPointInWorld(const ShellDef& d, const Eigen::Vector2f& material);

struct ShellLevelSet;
struct ShellBurning;
struct SolidShell;
/// Each lattice point's area on the flammable sheet: its dual cell's overlap with the rectangle, 0 inside
/// the non-flammable `keep` region.
void shellBurnWeights(const ShellLevelSet& ls, std::vector<float>& weight);
/// Copies the lattice's temperature and Y (up to yMax, full combustion) to the mesh nodes (every node is
/// a lattice point).
void copyReactionToNodes(const ShellBurning& burning, float yMax, SolidShell& sh);
/// shell_burn (paper section IX): each flammable lattice point's temperature relaxes toward the air on
/// both sides of the sheet, ignites at the ignition temperature (or when a scene's `ignite` lights it),
/// and advances Y; records the gas the reaction releases for shell_fuel.
SystemDesc makeShellBurnSystem(const SceneDef& scene, Entity fluid);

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
/// The fluid domain's wall sides as planes the solids and shells collide with (open sides are not walls).
/// The dynamics add them where the solids bound the fluid (solidsBoundFluid); the fluid has its own walls.
std::vector<KinematicObject> domainWallObjects(const FluidDef& fluid);
/// Throws SceneError naming the solid or shell (/solids/i, /shells/i) when, where the dynamics collide
/// with the domain's walls, a moving one starts beyond a wall. After createDynamicsEntities.
void checkSolidsInsideDomainWalls(World& world, const SceneDef& scene);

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
