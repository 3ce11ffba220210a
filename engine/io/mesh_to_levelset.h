#pragma once
/// \file
/// Triangle meshes from Wavefront OBJ files, and their signed distance on a grid (solids, obstacles and
/// liquids given as meshes). The distance comes from OpenVDB's tools::meshToLevelSet (included only by
/// the .cpp), copied densely into a cell-centred Array3f: phi < 0 inside, world units, exact within a
/// narrow band and clamped to +-band outside it.
#include <array>
#include <filesystem>
#include <vector>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"
#include "engine/io/io_error.h"

namespace mb {

/// A triangle mesh: vertex positions (world units) and counter-clockwise or clockwise triangles (the
/// orientation does not matter for the distance; it must be closed for the sign to mean inside).
struct TriangleMesh {
  std::vector<Vec3f> vertices;
  std::vector<std::array<int, 3>> triangles;
};

/// Reads the geometry of an OBJ file: `v x y z [w]` vertices and `f` faces whose corners are `a`, `a/t`,
/// `a//n` or `a/t/n` with 1-based or negative (relative) indices; polygons with more than three corners
/// are split into a fan. Every other statement (vt, vn, o, g, s, usemtl, mtllib, l, p, comments) is
/// ignored. Throws IoError naming the line for a malformed number or an index out of range, and when
/// the file cannot be read.
TriangleMesh readObj(const std::filesystem::path& path);

/// Writes an OBJ (vertices and triangles only), atomically; for tests and tools. Throws IoError.
void writeObj(const std::filesystem::path& path, const TriangleMesh& mesh);

/// Signed distance of a closed mesh at the cell centres of g into phi (resized to nx*ny*nz): exact within
/// bandCells cells of the surface (OpenVDB meshToLevelSet, half width bandCells voxels, voxel centres on
/// the cell centres), +-bandCells * dx beyond it (inside negative). Parallel dense copy. Throws
/// std::invalid_argument for an index out of range, bandCells < 1 or dx under kVdbMinVoxelSize.
void meshToLevelSet(const TriangleMesh& mesh, const GridShape& g, int bandCells, Array3f& phi);

}  // namespace mb
