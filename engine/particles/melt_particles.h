#pragma once
/// \file
/// The liquid particles a melting solid holds (Losasso et al. 2006, section VI, Fig. 11): seeded at
/// the start inside the solid in material space, with the particle level set's density (particles per
/// fluid cell) and radius rule; each leaves the solid once the material level set has passed it by its
/// radius, phi(X_p) > r_p, and then becomes a removed particle of the liquid (the caller places it in
/// the world through its element's embedding weights).
///
/// Particles are kept sorted by the material grid's 8^3 tile that holds them, so a step looks only at
/// the tiles the band passes through: the work grows with the melting surface, not the solid's volume.
/// A particle that left keeps its slot (radius < 0) until enough have left to compact the arrays.
/// Every loop is parallel over independent tiles or serial in a fixed order: the same particles leave
/// in the same order at any thread count.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "engine/grid/grid.h"
#include "engine/mesh/material_grid.h"
#include "engine/mesh/tet_mesh.h"
#include "engine/particles/particle_level_set.h"

namespace mb {

/// The particles of one solid, material positions (m) and radii (m; < 0: left the solid).
struct MeltParticleArrays {
  std::vector<Vec3f> position;
  std::vector<float> radius;
  std::size_t size() const { return position.size(); }
  void resize(std::size_t n) { position.resize(n, Vec3f::Zero()); radius.resize(n); }
};

/// Derived from the arrays: the particles of each tile of the material grid's tile grid (a range, as
/// the arrays are sorted by tile) and the tiles that hold any.
struct MeltParticleIndex {
  std::vector<std::uint32_t> begin;     ///< tileGridSize + 1 offsets
  std::vector<std::uint32_t> occupied;  ///< tiles holding particles, ascending
  std::size_t indexedSize = 0;          ///< arrays' size when built; another size means rebuild
  bool valid = false;
};

/// phi of the material grid at material point p, trilinear between the lattice points (spacing
/// lattice.unit()), clamped to the box as MaterialGrid::atClamped.
double sampleMaterialPhi(const MaterialGrid& g, const BccLattice& lattice, const Vec3d& p);

/// Seeds the particles of a solid: every cell of `fluid` that overlaps the lattice's box draws
/// opt.particlesPerCell points (a Kronecker low-discrepancy sequence, shifted per cell by
/// particleRandom(opt.seed, key, cell)), so the count inside the solid measures its volume to well under a
/// percent; those with phi(X) < 0 are kept, with r = clamp(-phi, r_min, r_max) (Enright's radius rule,
/// r in units of the fluid's dx). The result is sorted by tile (stable within a tile, cells in order).
/// Returns the particle count.
std::size_t seedMeltParticles(const MaterialGrid& phi, const BccLattice& lattice, const GridShape& fluid,
                              const ParticleLevelSetOptions& opt, std::uint64_t key, MeltParticleArrays& out);

/// Builds `index` for `p` (sorted by tile) on grid `g`'s tile grid.
void indexMeltParticles(const MaterialGrid& g, const BccLattice& lattice, const MeltParticleArrays& p,
                        MeltParticleIndex& index);

/// Buffers of findEscapedMeltParticles, sized on first use and reused.
struct MeltScanWorkspace {
  std::vector<float> tileMax;                     ///< per band tile: its largest phi
  std::vector<std::vector<std::uint32_t>> found;  ///< per occupied tile: what left there
};

/// Appends to `out` (ascending) every particle still in the solid whose sphere is now outside it:
/// phi(X_p) > r_p, or phi at the clamp (+background: the band has moved past it). Tiles wholly inside
/// (no values, negative sign), and band tiles whose neighbourhood holds no phi > 0 (the front has not
/// reached them), are skipped without reading their particles.
void findEscapedMeltParticles(const MaterialGrid& g, const BccLattice& lattice, const MeltParticleArrays& p,
                              const MeltParticleIndex& index, MeltScanWorkspace& ws, std::vector<std::uint32_t>& out);

/// Removes the particles with radius < 0 (stable) and rebuilds `index`. Returns how many were removed.
std::size_t compactMeltParticles(const MaterialGrid& g, const BccLattice& lattice, MeltParticleArrays& p,
                                 MeltParticleIndex& index);

}  // namespace mb
