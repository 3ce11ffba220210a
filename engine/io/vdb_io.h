#pragma once
/// \file
/// OpenVDB frames (DESIGN.md part 3: frames/fluid.NNNN.vdb). Dense engine grids go in, sparse VDB grids
/// come out: scalars as FloatGrid (fog volume or narrow-band level set), the MAC velocity as one staggered
/// Vec3SGrid. OpenVDB itself is included only by vdb_io.cpp, so nothing here drags it into other files.
///
/// Index space: voxel (i,j,k) of every grid is cell (i,j,k) of the GridShape. The transform is linear
/// with voxel size dx, translated so that the voxel centre (OpenVDB puts voxel centres at integer index
/// coordinates) lands on shape.cellCenter(i,j,k) = origin + dx*(i+0.5, j+0.5, k+0.5).
#include <cstddef>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"
#include "engine/io/io_error.h"

namespace mb {

/// The smallest voxel OpenVDB's linear transforms accept: its ScaleMap refuses a scale whose determinant
/// dx^3 is under 3e-15 ("Non-zero scale values required"), dx = 1.44e-5 m; rounded up. The scene loader
/// refuses finer fluid grids and mesh voxels (naming the field), since a frame or a mesh's distance could
/// not be made at that scale.
constexpr double kVdbMinVoxelSize = 1.5e-5;

/// One cell-centred scalar field to write (shape nx*ny*nz).
struct VdbScalarView {
  std::string name;              ///< the grid's name in the file ("density", "surface", ...)
  const Array3f* data = nullptr;
  /// Level set: class GRID_LEVEL_SET, background = `background` (the half band width in world units,
  /// which must be > 0), values clamped to [-background, background], voxels with |phi| >= background
  /// inactive and inactive regions sign-filled (inside -background, outside +background).
  bool levelSet = false;
  float background = 0;          ///< fog: the value of inactive voxels (usually 0)
  /// Fog: voxels with |value - background| <= tolerance stay inactive (and read back as background).
  float tolerance = 0;
};

/// The MAC velocity: u (nx+1,ny,nz), v (nx,ny+1,nz), w (nx,ny,nz+1) on the faces of the shape.
/// Written as a Vec3SGrid of class GRID_STAGGERED, vector type VEC_CONTRAVARIANT_RELATIVE: voxel (i,j,k)
/// holds (u(i,j,k), v(i,j,k), w(i,j,k)), the velocities on the lower x, y and z faces of cell (i,j,k)
/// (OpenVDB's staggered convention). Voxels run over 0..nx, 0..ny, 0..nz so the upper boundary faces are
/// kept; components that do not exist there are 0. Voxels whose three components all have
/// |value| <= tolerance stay inactive.
struct VdbVectorView {
  std::string name = "vel";
  const Array3f* u = nullptr;
  const Array3f* v = nullptr;
  const Array3f* w = nullptr;
  float tolerance = 0;
};

/// Writes one frame: every view becomes one grid, `meta` becomes file-level float metadata (e.g.
/// {"time", 0.25}, {"frame", 3}). Atomic (temporary + rename). Grids are built in parallel, one 8^3
/// leaf per task, and saved with Blosc compression of active values (falls back to zip when the library
/// has no Blosc). Throws IoError for a bad view (null data, wrong shape, non-positive level-set band) or
/// a failed write.
void writeVdbFrame(const std::filesystem::path& path, const GridShape& shape, const std::vector<VdbScalarView>& scalars,
                   const std::vector<VdbVectorView>& vectors, const std::map<std::string, double>& meta = {});

/// What a file says about one of its grids.
struct VdbGridInfo {
  std::string name;
  std::string valueType;   ///< OpenVDB's type name: "float", "vec3s", ...
  std::string gridClass;   ///< "level set", "fog volume", "staggered" or "unknown"
  std::string vectorType;  ///< for vector grids: "invariant", "covariant", "covariant normalize",
                           ///< "contravariant relative" or "contravariant absolute"; else ""
  double voxelSize = 0;    ///< uniform voxel size (x component of the transform's voxel size)
  Vec3d voxel0World = Vec3d::Zero();  ///< index-to-world of voxel (0,0,0)
  bool linearTransform = false;
  bool uniformScale = false;
  std::size_t activeVoxels = 0;
  double background = 0;   ///< scalar grids: background value; vector grids: x component
};

/// The grids of a file and its file-level metadata (numbers only; other kinds are skipped).
struct VdbFileInfo {
  std::vector<VdbGridInfo> grids;
  std::map<std::string, double> meta;
};

/// Lists a file's grids without reading their voxels beyond what is needed to count active ones.
VdbFileInfo readVdbInfo(const std::filesystem::path& path);

/// A float grid read back densely on a shape (for tests and tools).
struct VdbScalarGrid {
  std::string name;
  bool levelSet = false;
  float background = 0;
  Array3f data;     ///< value at voxel (i,j,k), inactive voxels included, on nx*ny*nz
  Array3u8 active;  ///< 1 where voxel (i,j,k) is active
  std::size_t activeOutside = 0;  ///< active voxels that fall outside the shape (should be 0)
};
/// Every FloatGrid of the file, sampled at voxels (i,j,k) of `shape`, in file order.
std::vector<VdbScalarGrid> readVdbScalars(const std::filesystem::path& path, const GridShape& shape);

/// A staggered vector grid read back onto the MAC face arrays of a shape.
struct VdbVectorGrid {
  std::string name;
  bool staggered = false;
  Array3f u, v, w;  ///< (nx+1,ny,nz), (nx,ny+1,nz), (nx,ny,nz+1)
  Array3u8 active;  ///< (nx+1,ny+1,nz+1): 1 where voxel (i,j,k) is active
};
/// Every Vec3SGrid of the file, unpacked onto face arrays of `shape`, in file order.
std::vector<VdbVectorGrid> readVdbVectors(const std::filesystem::path& path, const GridShape& shape);

}  // namespace mb
