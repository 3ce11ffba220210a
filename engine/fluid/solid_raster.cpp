#include "engine/fluid/solid_raster.h"

#include <Eigen/LU>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <cmath>

#include "engine/core/parallel.h"

namespace mb {

namespace {

// Offsets of the sampled lines from the cell-centre lines, in dx (irrational, far below any tolerance
// that matters, far above double rounding of coordinates of order 1e3 dx).
constexpr double kLineOffsetB = 3.1830988618379067e-7;
constexpr double kLineOffsetC = 2.7182818284590452e-7;
constexpr std::size_t kTriangleBlock = 512;

}  // namespace

void lineCrossings(const GridShape& g, int axis, const std::vector<Vec3f>& vertices,
                   const std::vector<std::array<int, 3>>& triangles, std::vector<LineCrossing>& out) {
  const int a = axis, b = (axis + 1) % 3, c = (axis + 2) % 3;
  const int n[3] = {g.nx, g.ny, g.nz};
  const std::size_t nt = triangles.size();
  const std::size_t blocks = (nt + kTriangleBlock - 1) / kTriangleBlock;
  std::vector<std::vector<LineCrossing>> partial(blocks);
  const double inv = 1.0 / g.dx;
  parallelBlocks(blocks, 1, [&](std::size_t b0, std::size_t b1) {
    for (std::size_t blk = b0; blk < b1; ++blk) {
      std::vector<LineCrossing>& local = partial[blk];
      const std::size_t t1 = std::min(nt, (blk + 1) * kTriangleBlock);
      for (std::size_t t = blk * kTriangleBlock; t < t1; ++t) {
        // Vertices in cell units relative to the grid origin.
        Vec3d p[3];
        for (int k = 0; k < 3; ++k) p[k] = (vertices[std::size_t(triangles[t][std::size_t(k)])].cast<double>() - g.origin) * inv;
        const double area = (p[1][b] - p[0][b]) * (p[2][c] - p[0][c]) - (p[2][b] - p[0][b]) * (p[1][c] - p[0][c]);
        if (area == 0.0) continue;  // seen edge-on from this axis: no line crosses it
        const double lo[2] = {std::min({p[0][b], p[1][b], p[2][b]}), std::min({p[0][c], p[1][c], p[2][c]})};
        const double hi[2] = {std::max({p[0][b], p[1][b], p[2][b]}), std::max({p[0][c], p[1][c], p[2][c]})};
        // Lines sit at index + 0.5 + offset.
        const int jb0 = std::max(0, int(std::ceil(lo[0] - 0.5 - kLineOffsetB)));
        const int jb1 = std::min(n[b] - 1, int(std::floor(hi[0] - 0.5 - kLineOffsetB)));
        const int jc0 = std::max(0, int(std::ceil(lo[1] - 0.5 - kLineOffsetC)));
        const int jc1 = std::min(n[c] - 1, int(std::floor(hi[1] - 0.5 - kLineOffsetC)));
        for (int jc = jc0; jc <= jc1; ++jc)
          for (int jb = jb0; jb <= jb1; ++jb) {
            const double qb = jb + 0.5 + kLineOffsetB, qc = jc + 0.5 + kLineOffsetC;
            // Barycentric coordinates in the projected triangle.
            const double w0 = ((p[1][b] - qb) * (p[2][c] - qc) - (p[2][b] - qb) * (p[1][c] - qc)) / area;
            const double w1 = ((p[2][b] - qb) * (p[0][c] - qc) - (p[0][b] - qb) * (p[2][c] - qc)) / area;
            const double w2 = 1.0 - w0 - w1;
            if (w0 < 0.0 || w1 < 0.0 || w2 < 0.0) continue;
            LineCrossing x;
            x.line = std::uint32_t(jb + std::size_t(n[b]) * std::size_t(jc));
            x.s = g.origin[a] + g.dx * (w0 * p[0][a] + w1 * p[1][a] + w2 * p[2][a]);
            x.sign = area > 0.0 ? 1 : -1;
            x.triangle = std::uint32_t(t);
            x.bary = {float(w0), float(w1), float(w2)};
            local.push_back(x);
          }
      }
    }
  });
  out.clear();
  std::size_t total = 0;
  for (const auto& p : partial) total += p.size();
  out.reserve(total);
  for (const auto& p : partial) out.insert(out.end(), p.begin(), p.end());
  // A total order (a triangle crosses a line at most once), so the result is the same at any thread count.
  // TBB's sort hands the elements between its own tasks, which ThreadSanitizer cannot see (libtbb is not
  // instrumented), so under TSan it runs on this thread (engine/core/parallel.h).
  serialUnderTsan([&] {
    tbb::parallel_sort(out.begin(), out.end(), [](const LineCrossing& x, const LineCrossing& y) {
      if (x.line != y.line) return x.line < y.line;
      if (x.s != y.s) return x.s < y.s;
      return x.triangle < y.triangle;
    });
  });
}

void insideCells(const GridShape& g, const std::vector<Vec3f>& vertices, const std::vector<std::array<int, 3>>& triangles,
                 std::vector<std::uint32_t>& cells, std::vector<LineCrossing>& scratch) {
  lineCrossings(g, 0, vertices, triangles, scratch);
  // x lines: line = j + ny k, so the lines are in the order of the cells' linear index.
  std::size_t first = 0;
  while (first < scratch.size()) {
    std::size_t last = first;
    while (last < scratch.size() && scratch[last].line == scratch[first].line) ++last;
    const std::uint32_t line = scratch[first].line;
    const std::size_t rowBase = std::size_t(line) * std::size_t(g.nx);
    int winding = 0;
    for (std::size_t e = first; e < last; ++e) {
      // The ray along +x enters where the outward normal points against it (sign < 0).
      winding -= scratch[e].sign;
      if (winding == 0) continue;
      const double from = scratch[e].s;
      const double to = e + 1 < last ? scratch[e + 1].s : from;
      // Cell centres origin + (i + 0.5) dx in [from, to).
      const int i0 = std::max(0, int(std::ceil((from - g.origin.x()) / g.dx - 0.5)));
      const int i1 = std::min(g.nx - 1, int(std::ceil((to - g.origin.x()) / g.dx - 0.5)) - 1);
      for (int i = i0; i <= i1; ++i) cells.push_back(std::uint32_t(rowBase + std::size_t(i)));
    }
    first = last;
  }
}

void crossedFaces(const GridShape& g, int axis, const std::vector<Vec3f>& vertices,
                  const std::vector<std::array<int, 3>>& triangles, std::vector<FaceHit>& out,
                  std::vector<LineCrossing>& scratch) {
  lineCrossings(g, axis, vertices, triangles, scratch);
  const int a = axis, b = (axis + 1) % 3;
  const int n[3] = {g.nx, g.ny, g.nz};
  // Face array dims: n_a + 1 along the axis.
  std::size_t dims[3] = {std::size_t(g.nx), std::size_t(g.ny), std::size_t(g.nz)};
  dims[a] += 1;
  out.clear();
  for (const LineCrossing& x : scratch) {
    // The segment between centres i-1 and i holds s: i = floor((s - origin) / dx + 0.5).
    const int i = int(std::floor((x.s - g.origin[a]) / g.dx + 0.5));
    if (i < 1 || i > n[a] - 1) continue;
    const int jb = int(x.line % std::uint32_t(n[b])), jc = int(x.line / std::uint32_t(n[b]));
    int idx[3];
    idx[a] = i;
    idx[b] = jb;
    idx[(axis + 2) % 3] = jc;
    const std::size_t face = std::size_t(idx[0]) + dims[0] * (std::size_t(idx[1]) + dims[1] * std::size_t(idx[2]));
    out.push_back({face, x.triangle, x.bary});
  }
  std::stable_sort(out.begin(), out.end(), [](const FaceHit& x, const FaceHit& y) { return x.face < y.face; });
  out.erase(std::unique(out.begin(), out.end(), [](const FaceHit& x, const FaceHit& y) { return x.face == y.face; }),
            out.end());
}

bool tetBarycentric(const Vec3d& a, const Vec3d& b, const Vec3d& c, const Vec3d& d, const Vec3d& p,
                    std::array<double, 4>& w) {
  Eigen::Matrix3d m;
  m.col(0) = b - a;
  m.col(1) = c - a;
  m.col(2) = d - a;
  const double det = m.determinant();
  if (!(std::abs(det) > 0.0)) return false;
  const Vec3d l = m.inverse() * (p - a);
  w = {1.0 - l.x() - l.y() - l.z(), l.x(), l.y(), l.z()};
  return true;
}

}  // namespace mb
