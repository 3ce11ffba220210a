#pragma once
/// \file
/// Removed particles of the particle level set (Losasso, Irving, Guendelman, Fedkiw 2006, section VI;
/// Foster & Fedkiw 2001; Enright, Marschner, Fedkiw 2002): negative particles that escaped the liquid too
/// far to be corrected, and the particles a melting solid sheds, fly ballistically as droplets, collide
/// with the walls and obstacles, and either fall back into the liquid (phi(x) < -r: they become negative
/// particle level set particles again) or, where they gather densely enough, turn cells into liquid and
/// are then reincorporated. The new liquid carries the droplets' momentum through
/// writeConvertedFaceVelocities.
///
/// Conventions as in particle_level_set.h: phi cell-centred, phi < 0 inside the liquid, world units.
/// The order of removed particles never depends on the thread count: transfers and compactions are
/// stable serial passes, the per-particle work is independent and parallel.
#include <cstddef>
#include <cstdint>
#include <vector>

#include <Eigen/Geometry>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"
#include "engine/mesh/material_grid.h"
#include "engine/mesh/tet_mesh.h"
#include "engine/particles/particle_level_set.h"

namespace mb {

/// Removed (spray) particles as a structure of arrays (all arrays have size()).
struct RemovedParticles {
  std::vector<Vec3f> position;  ///< world position
  std::vector<Vec3f> velocity;  ///< world velocity (m/s)
  std::vector<float> radius;    ///< world units: the sphere that converts cells and is reincorporated

  std::size_t size() const { return position.size(); }
  void resize(std::size_t n) {
    position.resize(n, Vec3f::Zero()); velocity.resize(n, Vec3f::Zero()); radius.resize(n);
  }
  void clear() { resize(0); }
  /// Appends one particle (e.g. one shed by a melting solid, with the solid's velocity there).
  void push(const Vec3f& p, const Vec3f& v, float r) {
    position.push_back(p); velocity.push_back(v); radius.push_back(r);
  }
};

/// What transferRemovedParticles did.
struct RemovedTransferStats {
  std::size_t moved = 0;    ///< negative particles appended to the removed set
  std::size_t dropped = 0;  ///< positive particles deleted
};

/// Takes every particle adjustParticleRadii marked removed out of `ps` (stable compaction). Negative ones
/// are appended to `rp` in particle order with the MAC velocity at their position (trilinear per face
/// grid, sampleMacVelocity) and their radius; positive ones are deleted. Returns the counts.
RemovedTransferStats transferRemovedParticles(const GridShape& g, const Array3f& u, const Array3f& v,
                                              const Array3f& w, ParticleSet& ps, RemovedParticles& rp);

/// Parameters of the ballistic motion and the collisions.
struct RemovedParticleOptions {
  Vec3d gravity = Vec3d(0, -9.81, 0);  ///< m/s^2
  double friction = 0.5;               ///< Coulomb coefficient mu of wall and obstacle contacts
  /// Wall sides stop particles (the centre stays r inside the box); a particle whose centre crosses an
  /// open side has left the domain and is deleted.
  DomainBoundary boundary = {BoundaryKind::Wall, BoundaryKind::Wall, BoundaryKind::Wall,
                             BoundaryKind::Wall, BoundaryKind::Wall, BoundaryKind::Wall};
};

/// Advances every removed particle over dt in free flight, x += v dt + g dt^2/2, v += g dt (exact for
/// constant gravity), then resolves contacts: against the domain walls, and against obstacles given by
/// `solidPhi` (cell-centred signed distance of the solids, < 0 inside; null or empty for none). A
/// contact projects the centre out along the normal, removes the normal velocity into the surface
/// (inelastic) and applies Coulomb friction to the tangential velocity, |dv_t| <= mu |dv_n|. A particle
/// whose projection would still leave its centre inside an obstacle (phi_s(x) < 0) goes back to where it
/// started the step, at rest. Parallel over particles; particles leaving through open sides are deleted
/// (stable compaction). Returns how many left the domain.
std::size_t advanceRemovedParticles(const GridShape& g, const RemovedParticleOptions& opt, const Array3f* solidPhi,
                                    double dt, RemovedParticles& rp);

/// Where a rigid or kinematic solid is: a material point X is at x + R(q) (X - c) and moves at
/// v + omega x (R (X - c)). The identity (the defaults) is a kinematic solid, at rest where it was made.
struct SolidPlacement {
  Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
  Vec3d x = Vec3d::Zero(), c = Vec3d::Zero(), v = Vec3d::Zero(), omega = Vec3d::Zero();
};

/// Contact of the spray with a solid given by its material level set (phi < 0 inside, on `lattice`'s
/// points) and its placement: a particle whose centre is inside the solid moves out to its surface along
/// the level set's normal, and its velocity relative to the solid loses its part into the surface, the
/// tangential part at most mu times that (as the obstacle contact of advanceRemovedParticles). Melt falling
/// from a block's top lands on it instead of passing through. Parallel over particles. Returns how many
/// were in contact.
std::size_t collideRemovedParticlesWithSolid(const MaterialGrid& phi, const BccLattice& lattice,
                                             const SolidPlacement& placement, double friction, RemovedParticles& rp);

/// Buffers of collideRemovedParticlesWithDeformedSolid, reused across calls.
struct DeformedContactWorkspace {
  std::vector<std::pair<std::uint32_t, std::uint32_t>> keyed;  ///< (fluid cell, droplet), sorted
  std::vector<int> element;                                    ///< per droplet: the element holding it
};

/// The same contact for a deformable solid, whose world map is its mesh: `x` and `v` hold the world position
/// and velocity of every node of `mesh` (x, y, z per node, in node order: SolidMotion). A droplet inside an
/// element (the lowest-numbered one that holds it) takes that element's barycentric weights into material
/// space (the embedding of paper section IV); inside the solid's level set it moves to the surface point
/// nearest in material space, mapped back through the element, and its velocity relative to the solid's
/// there (interpolated from the nodes) loses its part into the surface, whose world normal is the material
/// one through the element's inverse transpose deformation gradient. Droplets are binned by the cells of
/// `g`, so each element tests only those in the cells its box overlaps. Melt dripping from the top of an
/// elastic body lands on it instead of falling through. Returns how many were in contact.
std::size_t collideRemovedParticlesWithDeformedSolid(const GridShape& g, const MaterialGrid& phi, const BccLattice& lattice,
                                                     const TetMesh& mesh, const std::vector<double>& x,
                                                     const std::vector<double>& v, double friction, RemovedParticles& rp,
                                                     DeformedContactWorkspace& ws);

/// Buffers of the reincorporation, sized on first use and then reused; they also hold what the last
/// reincorporateRemovedParticles converted, for writeConvertedFaceVelocities.
struct RemovedWorkspace {
  std::vector<std::uint8_t> action;          ///< per removed particle: 0 stays, 1 reincorporated, 2 converts
  std::vector<std::uint32_t> cellOf;         ///< per removed particle: the cell that holds it
  Array3<std::int32_t> count;                ///< removed particles per cell (zero outside `counted`)
  std::vector<std::uint32_t> counted;        ///< cells with a count, to clear next time
  Array3u8 converted;                        ///< 1: cell turned liquid by the last reincorporation
  std::vector<std::uint32_t> convertedCells;  ///< those cells (linear index), in conversion order
  std::vector<float> cx, cy, cz, cvx, cvy, cvz, cr;  ///< the converting particles (position, velocity, radius)
  Array3f sumU, sumV, sumW, weightU, weightV, weightW;  ///< face velocity accumulators
  std::vector<std::uint32_t> touchedU, touchedV, touchedW;  ///< accumulator entries to clear next time
};

/// What reincorporateRemovedParticles did.
struct ReincorporationStats {
  std::size_t reincorporated = 0;  ///< back inside the liquid (phi(x) < -r)
  std::size_t converting = 0;      ///< particles whose sphere reached a cell centre (then reincorporated)
  std::size_t cellsConverted = 0;  ///< cells that were air (phi >= 0) and are now liquid
};

/// Reincorporation (Losasso et al. 2006 section VI, Fig. 11: removed particles "move ballistically ...
/// until they occur in high enough density to convert grid nodes into fluid"). Each removed particle with
/// phi(x) < -r is back inside the liquid. The others are counted per cell: a cell holding c >
/// sprayConversionFraction * particlesPerCell of them is a liquid fraction f = min(1, c / particlesPerCell)
/// of a cell (one negative particle stands for 1/particlesPerCell of a cell of liquid), and takes
/// phi(x_c) = min(phi(x_c), (1/2 - f) dx), the value of a plane cutting that fraction off the cell; its
/// particles convert. Sparser spray stays in flight: turning every droplet's cell into liquid would add
/// far more liquid than the droplets carry. Both kinds are appended to `ps` as negative particles (radius
/// clamped to [r_min, r_max] of `opt`), in removed-particle order, and leave `rp` (stable compaction).
/// Cells that were air and are now liquid, and the converting particles, are kept in `ws` for
/// writeConvertedFaceVelocities. Positive particles of `ps` in those cells are marked removed (the next
/// transferRemovedParticles deletes them): the cell is liquid now, and an air marker left in it would
/// carve it out again.
ReincorporationStats reincorporateRemovedParticles(const GridShape& g, const ParticleLevelSetOptions& opt,
                                                   Array3f& phi, RemovedParticles& rp, ParticleSet& ps,
                                                   RemovedWorkspace& ws);

/// Gives the liquid made by the last reincorporateRemovedParticles the momentum of the droplets that
/// made it: every face of a newly converted cell whose other side was not liquid before (a face shared
/// with the old liquid keeps its velocity) takes the weighted average of the normal velocity component
/// of the converting particles inside that cell, weight 1 - |x_f - x_p| / (2 dx) (> 0 for all six faces).
/// Returns the number of faces written.
std::size_t writeConvertedFaceVelocities(const GridShape& g, const Array3f& phi, RemovedWorkspace& ws,
                                         Array3f& u, Array3f& v, Array3f& w);

}  // namespace mb
