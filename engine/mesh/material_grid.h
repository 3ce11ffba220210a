#pragma once
/// \file
/// The solids' material-space background grid as a sparse narrow band (Losasso et al. 2006, sections
/// III-IV: the material level set "evolves on a background grid whose nodes coincide exactly with the
/// mesh nodes"; here a sparse uniform grid at the finest lattice spacing, on which every red-green node
/// lies). Points are grouped in tiles of 8^3; a tile holds values only where the band |phi| < background
/// passes, and every other tile only the sign of phi there (-background inside, +background outside).
/// Memory and work therefore grow with the boundary, not the volume; the only per-volume arrays are one
/// int and one byte per tile (1/512 of the points).
///
/// Tools over the band (the dense versions are engine/levelset/evolve.h and reinit.h):
///  - motion in the normal direction, phi_t = S |grad phi| (melting at speed S >= 0), HJ-WENO5
///    (hj_weno.h) with Godunov's Hamiltonian and TVD-RK3 (Osher & Fedkiw sections 3.4-3.5, 6.3-6.4);
///  - reinitialization by fast sweeping (Zhao 2005), which also moves the band: tiles near the interface
///    are added, tiles that fell entirely outside the band are dropped;
///  - the paper's fill of background points from a nodal mesh field: mesh nodes copy, other points
///    inside an element interpolate barycentrically from its four nodes, the rest are extrapolated.
/// Every loop is either parallel over independent points or serial in a fixed order, so results are
/// bit-identical at any thread count.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <vector>

#include "engine/grid/grid.h"
#include "engine/mesh/tet_mesh.h"

namespace mb {

/// Sparse tiles of lattice points. Point (a,b,c) is lattice coordinate (a,b,c), 0 <= a < dims.x() etc.
/// Tile t = (a,b,c) >> 3 has linear index tx + tiles.x (ty + tiles.y tz); its values are 512 floats,
/// local index (a&7) + 8 ((b&7) + 8 (c&7)). Tiles overlapping the far side of the box hold points outside
/// it: those are never read (lookups clamp to the box) and keep the tile's background value.
struct MaterialGrid {
  static constexpr int kTileBits = 3;
  static constexpr int kTileSize = 1 << kTileBits;
  static constexpr int kTilePoints = kTileSize * kTileSize * kTileSize;

  Vec3i dims = Vec3i::Zero();   ///< lattice points per axis
  Vec3i tiles = Vec3i::Zero();  ///< tiles per axis, ceil(dims / 8)
  float background = 1.0f;      ///< |phi| outside the band (world units)

  // State (checkpointed): the band tiles in ascending linear index, their values, and the sign of every
  // tile of the tile grid (used where the tile has no values).
  std::vector<std::int64_t> tileKeys;
  std::vector<float> values;          ///< kTilePoints per tile, in tileKeys order
  std::vector<std::int8_t> tileSign;  ///< -1 inside, +1 outside; one per tile of the tile grid

  /// Derived: slot (position in tileKeys) of every tile of the tile grid, -1 when it has no values.
  /// Rebuilt by rebuildIndex() (after a checkpoint load, MaterialLevelSet::visitFields calls it).
  std::vector<int> slot;

  std::size_t tileCount() const { return tileKeys.size(); }
  std::size_t pointCount() const { return values.size(); }
  std::size_t tileGridSize() const { return std::size_t(tiles.x()) * tiles.y() * tiles.z(); }
  std::int64_t tileIndex(int tx, int ty, int tz) const {
    return std::int64_t(tx) + std::int64_t(tiles.x()) * (std::int64_t(ty) + std::int64_t(tiles.y()) * tz);
  }
  /// Tile coordinates of the tile at `slot` s.
  Vec3i tileCoord(std::size_t s) const {
    const std::int64_t t = tileKeys[s];
    return Vec3i(int(t % tiles.x()), int((t / tiles.x()) % tiles.y()), int(t / (std::int64_t(tiles.x()) * tiles.y())));
  }
  static int localIndex(int a, int b, int c) { return (a & 7) | ((b & 7) << 3) | ((c & 7) << 6); }
  bool inBox(const Vec3i& l) const {
    return l.x() >= 0 && l.y() >= 0 && l.z() >= 0 && l.x() < dims.x() && l.y() < dims.y() && l.z() < dims.z();
  }
  /// Index into `values` of lattice point l (inside the box), or -1 when its tile has no values.
  std::ptrdiff_t find(const Vec3i& l) const {
    const int s = slot[std::size_t(tileIndex(l.x() >> 3, l.y() >> 3, l.z() >> 3))];
    return s < 0 ? -1 : std::ptrdiff_t(s) * kTilePoints + localIndex(l.x(), l.y(), l.z());
  }
  /// phi at lattice point l (inside the box): the stored value, or the tile's sign times background.
  float at(const Vec3i& l) const {
    const std::size_t t = std::size_t(tileIndex(l.x() >> 3, l.y() >> 3, l.z() >> 3));
    const int s = slot[t];
    if (s < 0) return tileSign[t] < 0 ? -background : background;
    return values[std::size_t(s) * kTilePoints + localIndex(l.x(), l.y(), l.z())];
  }
  /// The same with l clamped to the box (zero-gradient extension, as the dense tools do).
  float atClamped(const Vec3i& l) const {
    return at(Vec3i(std::clamp(l.x(), 0, dims.x() - 1), std::clamp(l.y(), 0, dims.y() - 1),
                    std::clamp(l.z(), 0, dims.z() - 1)));
  }
  /// Lattice coordinate of point `i` of `values`.
  Vec3i pointCoord(std::size_t i) const {
    const int local = int(i % kTilePoints);
    return tileCoord(i / kTilePoints) * kTileSize + Vec3i(local & 7, (local >> 3) & 7, local >> 6);
  }
  /// Rebuilds `slot` from tileKeys.
  void rebuildIndex();
  /// Bytes held (capacity) by the state and the index.
  std::size_t bytes() const;
};

/// Lattice distance function for buildMaterialGrid: signed distance (world units) at lattice point l.
/// Must be 1-Lipschitz (a signed distance or a CSG bound of one), so that one value per tile can rule
/// out the whole tile.
using LatticeDistance = std::function<double(const Vec3i&)>;

/// Builds the band of `dist` over a box of `dims` lattice points of spacing `dx`: a tile gets values when
/// |dist| at its centre is below background + its half diagonal, and keeps them only if some point has
/// |phi| < background. Values are clamped to +-background. Parallel over tiles; deterministic.
void buildMaterialGrid(const Vec3i& dims, double dx, float background, const LatticeDistance& dist, MaterialGrid& g);

/// Buffers of the band tools, allocated on first use and reused.
struct MaterialGridWorkspace {
  std::vector<float> old, stage1, stage2;     ///< evolution: the Runge-Kutta stages
  std::vector<double> dist;                   ///< reinitialization: unsigned distance being swept
  std::vector<std::uint8_t> fixed;            ///< reinitialization: 1 where the distance is known
  std::vector<std::int64_t> keys;             ///< re-banding: the new tile set
  std::vector<float> values;                  ///< re-banding: the new values
  std::vector<int> order;                     ///< sweeping: slots in one sweep direction's order
  std::vector<std::uint8_t> known, nextKnown; ///< fill: 0 unknown, else the layer it was filled in
  std::vector<float> next;                    ///< fill: the values of the layer being extrapolated
  std::vector<int> binOffset, binTets;        ///< fill: elements overlapping each tile (CSR)
};

/// phi += add on every band point, clamped to +-background (constant-rate melting: phi rises
/// uniformly, a distance function stays one; the tiles without values keep their sign).
void shiftBand(MaterialGrid& g, float add);

/// Moves the front along the normal at speed[i] >= 0 toward phi < 0 (melting: phi_t = S |grad phi|),
/// Godunov + HJ-WENO5 + TVD-RK3 on the band tiles, stencils reading the tiles' background values and
/// clamped to the box. `speed` has one value per point of `values`. Substeps keep
/// sqrt(3) max S dt_sub / dx <= cfl. Values stay within +-background. Returns the substep count.
int evolveBandNormalSpeed(MaterialGrid& g, const std::vector<float>& speed, double dx, double dt,
                          MaterialGridWorkspace& ws, double cfl = 0.5);

/// Reinitializes the band to signed distance and moves it with the interface. The band becomes every
/// tile within background of a tile where phi changes sign (new tiles start at their sign times
/// background), distances are swept outward by first-order Godunov fast sweeping (Zhao 2005; the same
/// updates, in an order that visits each point's upwind neighbours first, as reinit.h), and tiles left
/// with no point inside |phi| < background are dropped. Known distances: with keepBelow > 0, the points
/// with |phi| < keepBelow keep their values (a level set that is already a distance there, e.g. after
/// constant-rate melting, whose zero isocontour must not move at all); with keepBelow = 0 the points
/// next to the interface take the sub-cell distance of reinit.h (linear zero crossings per axis, and
/// |phi| / |grad phi|). Returns the sweep rounds done.
int reinitializeBand(MaterialGrid& g, double dx, MaterialGridWorkspace& ws, float keepBelow = 0.0f, int maxRounds = 3);

/// The paper's fill of the background grid from a nodal field on the red-green mesh (section IV):
/// band points that are mesh nodes copy the node's value (bit-exact), other band points inside an
/// element take the barycentric combination of its four nodes (the lowest-numbered containing element
/// wins, so the result is deterministic), and the rest are extrapolated layer by layer (each point the
/// average of its already filled 6-neighbours). Points that no layer reaches take `fallback`. `out` has
/// one value per point of `values`. The mesh must be on the grid's lattice (node coordinates < dims).
void fillBandFromMesh(const MaterialGrid& g, const TetMesh& mesh, const std::vector<float>& nodal, float fallback,
                      std::vector<float>& out, MaterialGridWorkspace& ws, int maxLayers = 64);

}  // namespace mb
