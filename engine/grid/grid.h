#pragma once
/// \file
/// The geometry of a uniform MAC grid: cell counts, spacing and the world position of its corner.
#include <Eigen/Core>
#include <array>
#include <cstdint>

namespace mb {

using Vec3d = Eigen::Vector3d;
using Vec3f = Eigen::Vector3f;
using Vec3i = Eigen::Vector3i;

/// Cell (i,j,k) spans [origin + dx*(i,j,k), origin + dx*(i+1,j+1,k+1)]. Its centre is at
/// origin + dx*(i+0.5, j+0.5, k+0.5). The x-face (i,j,k), 0 <= i <= nx, sits at x = origin.x + dx*i
/// and the centre of its y and z extent; nodes (cell corners) are at origin + dx*(i,j,k), 0 <= i <= nx.
struct GridShape {
  int nx = 0, ny = 0, nz = 0;
  double dx = 1.0;
  Vec3d origin = Vec3d::Zero();

  std::size_t cellCount() const { return std::size_t(nx) * ny * nz; }
  Vec3d cellCenter(int i, int j, int k) const {
    return origin + dx * Vec3d(i + 0.5, j + 0.5, k + 0.5);
  }
  Vec3d node(int i, int j, int k) const { return origin + dx * Vec3d(i, j, k); }
  Vec3d size() const { return dx * Vec3d(nx, ny, nz); }
};

/// Sides of the domain box, in the order used by every per-side array.
enum class Side : int { XMin = 0, XMax = 1, YMin = 2, YMax = 3, ZMin = 4, ZMax = 5 };

/// What lies beyond a side of the domain. Wall: no flow through it (Neumann pressure, zero normal
/// velocity). Open: free in- and outflow at ambient pressure (Dirichlet p = 0 in the ghost cell).
enum class BoundaryKind : std::uint8_t { Wall = 0, Open = 1 };
using DomainBoundary = std::array<BoundaryKind, 6>;
/// The sides' names in scene files (/fluid/boundary), in Side order.
inline constexpr const char* kSideNames[6] = {"x-", "x+", "y-", "y+", "z-", "z+"};

/// The kind of each cell for the pressure solve. Fluid cells carry an unknown; Solid cells are
/// obstacles (Neumann, their faces take the solid's velocity); Air cells are at p = 0 (free surface).
enum class CellKind : std::uint8_t { Fluid = 0, Solid = 1, Air = 2 };

}  // namespace mb
