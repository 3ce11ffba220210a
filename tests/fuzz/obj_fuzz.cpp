// libFuzzer target: Wavefront OBJ files (engine/io/mesh_to_levelset.*: readObj, then meshToLevelSet).
//
// OBJ files come from modelling tools and users, so any bytes must end in an IoError or a mesh, and a
// mesh readObj accepts must be safe to hand to the signed-distance builder, as the scene loader does.
// The grid is fitted to the mesh's bounding box at 8 cells across its longest side (the loader fits
// its grid to the box at the scene's voxel size): work per input stays bounded whatever the scale.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "engine/io/mesh_to_levelset.h"
#include "engine/io/vdb_io.h"
#include "tests/fuzz/fuzz_file.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static mb::fuzz::InputFile file(".obj");
  mb::TriangleMesh mesh;
  try {
    mesh = mb::readObj(file.write(data, size));
  } catch (const mb::IoError&) {
    return 0;  // refused, naming the line
  }
  if (mesh.triangles.empty()) return 0;
  mb::Vec3d lo = mb::Vec3d::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
  for (const mb::Vec3f& v : mesh.vertices) {
    lo = lo.cwiseMin(v.cast<double>());
    hi = hi.cwiseMax(v.cast<double>());
  }
  const double extent = (hi - lo).maxCoeff();
  if (!(extent > 0) || !std::isfinite(extent)) return 0;  // a flat point or line: nothing to fit a grid to
  const int band = 2;
  mb::GridShape g;
  g.dx = extent / 8;
  // The loader refuses voxels OpenVDB cannot transform (under kVdbMinVoxelSize, naming voxel_size);
  // meshToLevelSet throws std::invalid_argument for them (MeshToLevelSet.AVoxelOpenVdbCannotTransformIsRefused).
  if (g.dx < mb::kVdbMinVoxelSize) return 0;
  g.origin = lo - mb::Vec3d::Constant((band + 1) * g.dx);
  const mb::Vec3d cells = ((hi - lo) / g.dx).array().ceil() + 2.0 * (band + 1);
  g.nx = int(cells.x());
  g.ny = int(cells.y());
  g.nz = int(cells.z());
  mb::Array3f phi;
  mb::meshToLevelSet(mesh, g, band, phi);
  return 0;
}
