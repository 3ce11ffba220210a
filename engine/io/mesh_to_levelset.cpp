#include "engine/io/mesh_to_levelset.h"

#include <openvdb/openvdb.h>
#include <openvdb/tools/ChangeBackground.h>
#include <openvdb/tools/Dense.h>
#include <openvdb/tools/MeshToVolume.h>

#include <charconv>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <stdexcept>
#include <string>
#include <string_view>

#include "engine/core/parallel.h"
#include "engine/io/atomic_file.h"
#include "engine/io/vdb_io.h"

namespace mb {
namespace fs = std::filesystem;

namespace {

void initVdb() {
  static std::once_flag once;
  std::call_once(once, [] { openvdb::initialize(); });
}

/// Splits off the next whitespace-separated token of s (empty at the end).
std::string_view nextToken(std::string_view& s) {
  std::size_t b = 0;
  while (b < s.size() && (s[b] == ' ' || s[b] == '\t' || s[b] == '\r')) ++b;
  std::size_t e = b;
  while (e < s.size() && s[e] != ' ' && s[e] != '\t' && s[e] != '\r') ++e;
  const std::string_view t = s.substr(b, e - b);
  s.remove_prefix(e);
  return t;
}

bool parseDouble(std::string_view t, double& out) {
  // strtod accepts the exponent and sign forms OBJ writers produce; from_chars for double is not in every
  // libstdc++ we meet, so copy the token (short) and use strtod.
  if (t.empty() || t.size() > 64) return false;
  char buf[72];
  t.copy(buf, t.size());
  buf[t.size()] = 0;
  char* end = nullptr;
  out = std::strtod(buf, &end);
  return end == buf + t.size() && std::isfinite(out);
}

}  // namespace

TriangleMesh readObj(const fs::path& path) {
  const std::string text = readFile(path);
  TriangleMesh m;
  std::string_view rest(text);
  std::size_t lineNo = 0;
  std::vector<int> corners;
  while (!rest.empty()) {
    const std::size_t nl = rest.find('\n');
    std::string_view line = rest.substr(0, nl);
    rest.remove_prefix(nl == std::string_view::npos ? rest.size() : nl + 1);
    ++lineNo;
    auto fail = [&](const std::string& why) {
      throw IoError(path, "line " + std::to_string(lineNo) + ": " + why);
    };
    const std::string_view kw = nextToken(line);
    if (kw == "v") {
      double c[3];
      for (double& x : c)
        if (!parseDouble(nextToken(line), x)) fail("a vertex needs three finite coordinates");
      m.vertices.emplace_back(float(c[0]), float(c[1]), float(c[2]));
    } else if (kw == "f") {
      corners.clear();
      for (std::string_view t = nextToken(line); !t.empty(); t = nextToken(line)) {
        const std::string_view vi = t.substr(0, t.find('/'));
        int idx = 0;
        const auto r = std::from_chars(vi.data(), vi.data() + vi.size(), idx);
        if (r.ec != std::errc() || r.ptr != vi.data() + vi.size() || idx == 0) fail("bad face index '" + std::string(t) + "'");
        // 1-based; negative counts back from the last vertex read so far.
        const long n = long(m.vertices.size());
        const long z = idx > 0 ? long(idx) - 1 : n + idx;
        if (z < 0 || z >= n) fail("face index " + std::to_string(idx) + " out of range (" + std::to_string(n) + " vertices)");
        corners.push_back(int(z));
      }
      if (corners.size() < 3) fail("a face needs at least three corners");
      for (std::size_t c = 1; c + 1 < corners.size(); ++c)
        m.triangles.push_back({corners[0], corners[c], corners[c + 1]});
    }
  }
  return m;
}

void writeObj(const fs::path& path, const TriangleMesh& mesh) {
  std::string out;
  out.reserve(40 * (mesh.vertices.size() + mesh.triangles.size()) + 32);
  char buf[128];
  for (const Vec3f& v : mesh.vertices) {
    const int n = std::snprintf(buf, sizeof buf, "v %.9g %.9g %.9g\n", double(v.x()), double(v.y()), double(v.z()));
    out.append(buf, std::size_t(n));
  }
  for (const auto& t : mesh.triangles) {
    for (int c : t)
      if (c < 0 || std::size_t(c) >= mesh.vertices.size()) throw IoError(path, "triangle index out of range");
    const int n = std::snprintf(buf, sizeof buf, "f %d %d %d\n", t[0] + 1, t[1] + 1, t[2] + 1);
    out.append(buf, std::size_t(n));
  }
  writeFileAtomic(path, out);
}

namespace {
void meshToLevelSetImpl(const TriangleMesh& mesh, const GridShape& g, int bandCells, Array3f& phi) {
  initVdb();
  std::vector<openvdb::Vec3s> points;
  points.reserve(mesh.vertices.size());
  for (const Vec3f& v : mesh.vertices) points.emplace_back(v.x(), v.y(), v.z());
  std::vector<openvdb::Vec3I> tris;
  tris.reserve(mesh.triangles.size());
  for (const auto& t : mesh.triangles) {
    for (int c : t)
      if (c < 0 || std::size_t(c) >= mesh.vertices.size())
        throw std::invalid_argument("meshToLevelSet: triangle index out of range");
    tris.emplace_back(openvdb::Index32(t[0]), openvdb::Index32(t[1]), openvdb::Index32(t[2]));
  }
  // Voxel (i,j,k) centred on cell (i,j,k)'s centre, as in vdb_io.cpp: scale by dx, shift by the first
  // cell centre (OpenVDB puts voxel centres at integer index coordinates).
  auto xf = openvdb::math::Transform::createLinearTransform(g.dx);
  const Vec3d c0 = g.cellCenter(0, 0, 0);
  xf->postTranslate(openvdb::Vec3d(c0.x(), c0.y(), c0.z()));
  const float band = float(bandCells * g.dx);
  if (tris.empty()) {
    phi.resize(g.nx, g.ny, g.nz, band);
    return;
  }
  phi.resize(g.nx, g.ny, g.nz);  // every cell is written by the copy below
  openvdb::FloatGrid::Ptr grid = openvdb::tools::meshToLevelSet<openvdb::FloatGrid>(*xf, points, tris, float(bandCells));
  // The band is enforced on the tree, where it is narrow: inactive voxels and tiles become exactly +-band
  // (the sign-flooded background), active ones are clamped to it (OpenVDB's values reach the band edge but
  // may round past it). Then copyToDense writes every cell, a leaf's 512 values or a tile at a time.
  // Clamping every cell after the copy took 28 s of a 2 mm table (20.6M cells) in the fuzz build, whose
  // coverage hooks run at every comparison of such a loop; on the tree, 3.9 s (Release: 0.53 s either way).
  openvdb::tools::changeLevelSetBackground(grid->tree(), band);
  for (auto it = grid->beginValueOn(); it; ++it) it.setValue(std::clamp(*it, -band, band));
  openvdb::tools::Dense<float, openvdb::tools::LayoutXYZ> dense(
      openvdb::CoordBBox(openvdb::Coord(0, 0, 0), openvdb::Coord(g.nx - 1, g.ny - 1, g.nz - 1)), phi.ptr());
  openvdb::tools::copyToDense(*grid, dense, false);
}
}  // namespace

void meshToLevelSet(const TriangleMesh& mesh, const GridShape& g, int bandCells, Array3f& phi) {
  if (bandCells < 1) throw std::invalid_argument("meshToLevelSet: bandCells must be >= 1");
  if (!(g.dx >= kVdbMinVoxelSize))
    throw std::invalid_argument("meshToLevelSet: a voxel of " + std::to_string(g.dx) + " m is under the " +
                                std::to_string(kVdbMinVoxelSize) + " m OpenVDB can transform");
  // OpenVDB's mesh-to-volume loops and the grid's destruction: see serialUnderTsan.
  serialUnderTsan([&] { meshToLevelSetImpl(mesh, g, bandCells, phi); });
}

}  // namespace mb
