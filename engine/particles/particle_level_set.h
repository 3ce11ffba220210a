#pragma once
/// \file
/// The hybrid particle level set of Enright, Fedkiw, Ferziger, Mitchell 2002 ("A hybrid particle level
/// set method for improved interface capturing"), used by the paper for the liquid surface (Losasso et
/// al. 2006, section VI): marker particles of both signs live in a band around phi = 0, are advected
/// with the flow, and where a particle ends up on the wrong side of the interface (it "escaped") its
/// sphere rebuilds the level set there, undoing the numerical diffusion of the grid advection in thin
/// and under-resolved features.
///
/// Conventions: phi is cell-centred (world units, phi < 0 inside), particle positions are world
/// coordinates. A particle of sign s carries the sphere phi_p(x) = s (r_p - |x - x_p|).
/// Every tool is a plain function over a ParticleSet plus a reusable ParticleWorkspace. The order and
/// values of particles never depend on the thread count: new particles are written in cell order at
/// offsets from a serial prefix sum, random numbers come from a counter-based hash keyed by (seed,
/// generation, cell, slot), and deletion is a stable compaction.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"

namespace mb {

/// Marker particles as a structure of arrays (plain data; all arrays have size()). A position is one
/// element, as a mesh node's is: a host sees the positions as one (N, 3) array without a copy.
struct ParticleSet {
  std::vector<Vec3f> position;        ///< world position
  std::vector<float> radius;          ///< world units, in [minRadius, maxRadius] (Enright eq. 3.3)
  std::vector<std::int8_t> sign;      ///< +1: seeded in phi > 0, -1: seeded in phi < 0
  std::vector<std::uint8_t> removed;  ///< 1: escaped too far (Losasso et al. section VI: removed particles)

  std::size_t size() const { return position.size(); }
  /// Resizes every array (new entries are zero / not removed).
  void resize(std::size_t n) {
    position.resize(n, Vec3f::Zero()); radius.resize(n); sign.resize(n); removed.resize(n);
  }
  void clear() { resize(0); }
};

/// Parameters of the particle level set. Defaults follow Enright et al. 2002 section 3.
struct ParticleLevelSetOptions {
  int particlesPerCell = 64;      ///< particles seeded per band cell (Enright: 64 in 3D, 16 in 2D)
  double bandCells = 3.0;         ///< band half-width b_max in cells: cells with |phi| < b_max are seeded
  double minRadiusCells = 0.1;    ///< r_min = b_min (cells)
  double maxRadiusCells = 0.5;    ///< r_max (cells)
  double removeFactor = 1.5;      ///< escaped by more than removeFactor * r after correction -> removed
  /// Removed particles make liquid where they are dense enough (Losasso et al. 2006, section VI): a cell
  /// holding more than this fraction of particlesPerCell of them turns liquid (phi < 0). A negative particle stands
  /// for 1/particlesPerCell of a cell of liquid (that is the density they are seeded at), so the
  /// conversion creates about the volume the particles carry.
  double sprayConversionFraction = 0.5;
  int attractionIterations = 15;  ///< Enright's attraction step; 0 leaves the particles where drawn
  std::uint64_t seed = 0x5eed'0f'9157ULL;  ///< key of the counter-based random numbers
};

/// Buffers of the particle tools, sized on first use and then reused.
struct ParticleWorkspace {
  Array3f phiPlus, phiMinus;             ///< error correction: phi rebuilt by positive / negative particles
  Array3<std::int32_t> cellCount;        ///< reseeding: particles per cell
  std::vector<std::uint64_t> cellStart;  ///< reseeding: first new particle of each cell (prefix sum)
  std::vector<std::uint32_t> cellOf;     ///< reseeding: cell of each particle, or kNoCell to delete
};

/// Reseeding's marker of a particle to delete.
inline constexpr std::uint32_t kNoCell = 0xffffffffu;

/// Counter-based random number in [0,1) (SplitMix64 finalizer over the key), so a particle's values depend
/// on its cell and slot only, never on which thread made it.
double particleRandom(std::uint64_t seed, std::uint64_t generation, std::uint64_t cell, std::uint32_t slot,
                      std::uint32_t stream);

/// Clears `ps` and seeds opt.particlesPerCell particles in every band cell (|phi(cell)| < bandCells dx),
/// written in cell order. Each particle is drawn uniformly in its cell, takes the sign of phi there
/// (phi >= 0 counts as +1), is attracted toward a goal level drawn uniformly in s [r_min, b_max]
/// (Enright section 3.2: x += lambda (phi_goal - phi(x)) N(x), lambda halved until phi(x_new) lands in s
/// [r_min, b_max] inside the domain, at most attractionIterations tries; a particle that never lands
/// stays where it was drawn), and gets r = clamp(s phi(x), r_min, r_max). Returns the particle count.
std::size_t seedParticles(const GridShape& g, const Array3f& phi, const ParticleLevelSetOptions& opt,
                          ParticleSet& ps, ParticleWorkspace& ws);

/// Moves every particle (removed ones too: they keep following the flow until the caller turns them
/// into spray) through the MAC velocity over dt with one TVD-RK3 step (Shu & Osher; Enright uses
/// RK3 for the particles as for phi), the velocity trilinear on its faces (sampleMacVelocity's clamping).
/// The caller keeps dt to about a cell of motion per step. Parallel over particles, in batches of 16
/// that share each axis's (index, fraction) pairs among the three face grids and keep everything but the
/// corner loads in fixed-length SIMD loops; the positions equal the plain per-component RK3 bit for bit.
void advectParticles(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                     ParticleSet& ps);

/// The same RK3 step for any n points (advectParticles moves ps.position through it): the spray of a
/// prescribed-flow scene, where every piece of material moves with the flow.
void advectPositions(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                     Vec3f* position, std::size_t n);

/// Enright's error correction (section 3.3): every non-removed particle with s phi(x_p) < -r_p (on the
/// wrong side by more than its radius) raises phi+ = max(phi+, phi_p) (s = +1) or lowers
/// phi- = min(phi-, phi_p) (s = -1) at the 8 cell centres around it, starting from phi+ = phi- = phi;
/// then phi = |phi+| <= |phi-| ? phi+ : phi-. Max and min do not depend on the order of the particles,
/// so the parallel scatter (atomic compare-exchange) is bit-identical at any thread count. Apply after
/// advection and again after reinitialization. Returns the number of escaped particles.
std::size_t correctLevelSet(const GridShape& g, const ParticleLevelSetOptions& opt, const ParticleSet& ps,
                            Array3f& phi, ParticleWorkspace& ws);

/// Radius adjustment after correction (Enright eq. 3.3): every particle takes r = clamp(s phi(x_p), r_min,
/// r_max), so one on the wrong side takes r_min; a particle then escaped by more than removeFactor * r
/// (1.5 r_min = 0.15 dx with the defaults) is marked removed. Returns how many were newly removed.
std::size_t adjustParticleRadii(const GridShape& g, const Array3f& phi, const ParticleLevelSetOptions& opt,
                                ParticleSet& ps);

/// Marks removed the non-removed particles of sign `sign` whose sphere holds the centre of a one-cell
/// pocket: a cell where sign * phi is a local maximum over its six neighbours (to within 1e-6 dx) and all
/// six lie in the other phase (sign * phi < 0; a domain side imposes nothing). Only the particle keeps such
/// a pocket open: a positive (air) particle trapped in the liquid when two surfaces merge carves a bubble
/// of its radius at every correction (Enright's radius adjustment never flags it: after the correction it
/// sits on its own side), the grid advection fills it again, and each cycle takes liquid volume. PhysBAM's
/// water drivers delete positive particles in local-maximum cells every step
/// (PARTICLE_LEVELSET_UNIFORM::Delete_Particles_In_Local_Maximum_Phi_Cells); requiring the pocket to be
/// enclosed keeps the air gaps and slots that positive particles are there to protect. A sphere of radius
/// <= dx/2 holds at most its nearest cell centre, the one tested. Returns how many were marked; the caller
/// deletes them (transferRemovedParticles drops removed positive particles).
std::size_t markParticlesInLocalMaxima(const GridShape& g, const Array3f& phi, int sign, ParticleSet& ps);

/// What reseedParticles did.
struct ReseedStats {
  std::size_t deleted = 0;  ///< beyond the band (s phi > b_max + r_max) or in an overfull cell
  std::size_t added = 0;    ///< new particles in underfull band cells
};

/// Reseeding (Enright section 3.4, every few frames): deletes non-removed particles beyond the band
/// (s phi(x_p) > b_max + r_max) and, in a cell holding more than particlesPerCell non-removed
/// particles, the later ones in particle order; compacts stably; then fills every band cell holding
/// fewer than particlesPerCell with new particles made as in seedParticles (keyed by `generation`, so
/// each reseeding draws fresh values), appended in cell order. Removed particles are kept (the caller
/// owns them). Returns the counts.
ReseedStats reseedParticles(const GridShape& g, const Array3f& phi, const ParticleLevelSetOptions& opt,
                            std::uint64_t generation, ParticleSet& ps, ParticleWorkspace& ws);

/// Stable removal of the particles marked removed (for callers that discard them).
std::size_t compactRemovedParticles(ParticleSet& ps);

}  // namespace mb
