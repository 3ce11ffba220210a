#include "engine/mesh/tet_locator.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/LU>

#include "engine/core/parallel.h"

namespace mb {

namespace {
inline int floorDiv(int a, int b) { return a >= 0 ? a / b : -((-a + b - 1) / b); }
}  // namespace

void TetLocator::build(const TetMesh& mesh, int binUnits) {
  mesh_ = &mesh;
  binUnits_ = std::max(1, binUnits);
  const std::size_t nt = mesh.tetCount();
  offset_.assign(1, 0);
  list_.clear();
  inverse_.resize(nt);
  if (nt == 0) {
    bins_ = Vec3i::Zero();
    return;
  }
  Vec3i lo = mesh.nodeLattice[0], hi = lo;
  for (const Vec3i& l : mesh.nodeLattice) {
    lo = lo.cwiseMin(l);
    hi = hi.cwiseMax(l);
  }
  for (int d = 0; d < 3; ++d) lo_[d] = floorDiv(lo[d], binUnits_);
  for (int d = 0; d < 3; ++d) bins_[d] = floorDiv(hi[d], binUnits_) - lo_[d] + 1;
  parallelBlocks(nt, 4096, [&](std::size_t a, std::size_t b) {
    for (std::size_t e = a; e < b; ++e) {
      const auto& t = mesh.tets[e];
      const Vec3d x0 = mesh.nodeLattice[t[0]].cast<double>();
      Eigen::Matrix3d m;
      for (int c = 0; c < 3; ++c) m.col(c) = mesh.nodeLattice[t[c + 1]].cast<double>() - x0;
      inverse_[e] = m.inverse();
    }
  });
  const std::size_t nb = std::size_t(bins_.x()) * bins_.y() * bins_.z();
  offset_.assign(nb + 1, 0);
  // Two passes (count, then fill) in element order: each bin lists its elements ascending.
  for (int pass = 0; pass < 2; ++pass) {
    std::vector<int> cursor;
    if (pass == 1) {
      for (std::size_t b = 0; b < nb; ++b) offset_[b + 1] += offset_[b];
      list_.resize(std::size_t(offset_[nb]));
      cursor.assign(offset_.begin(), offset_.end() - 1);
    }
    for (std::size_t e = 0; e < nt; ++e) {
      const auto& t = mesh.tets[e];
      Vec3i a = mesh.nodeLattice[t[0]], b = a;
      for (int c = 1; c < 4; ++c) {
        a = a.cwiseMin(mesh.nodeLattice[t[c]]);
        b = b.cwiseMax(mesh.nodeLattice[t[c]]);
      }
      Vec3i blo, bhi;
      for (int d = 0; d < 3; ++d) {
        blo[d] = floorDiv(a[d], binUnits_) - lo_[d];
        bhi[d] = floorDiv(b[d], binUnits_) - lo_[d];
      }
      for (int z = blo.z(); z <= bhi.z(); ++z)
        for (int y = blo.y(); y <= bhi.y(); ++y)
          for (int x = blo.x(); x <= bhi.x(); ++x) {
            const std::size_t bin = std::size_t(x) + std::size_t(bins_.x()) * (std::size_t(y) + std::size_t(bins_.y()) * z);
            if (pass == 0) ++offset_[bin + 1];
            else list_[std::size_t(cursor[bin]++)] = int(e);
          }
    }
  }
}

TetLocator::Hit TetLocator::locate(const Vec3d& q, int searchBins) const {
  Hit best;
  if (!mesh_ || bins_.x() == 0) return best;
  double bestMin = -std::numeric_limits<double>::infinity();
  Vec3i c;
  for (int d = 0; d < 3; ++d) c[d] = int(std::floor(q[d] / binUnits_)) - lo_[d];
  auto scanBin = [&](int x, int y, int z, bool& found) {
    if (x < 0 || y < 0 || z < 0 || x >= bins_.x() || y >= bins_.y() || z >= bins_.z()) return;
    const std::size_t bin = std::size_t(x) + std::size_t(bins_.x()) * (std::size_t(y) + std::size_t(bins_.y()) * z);
    for (int k = offset_[bin]; k < offset_[bin + 1]; ++k) {
      const int e = list_[std::size_t(k)];
      const auto& t = mesh_->tets[std::size_t(e)];
      const Vec3d w = inverse_[std::size_t(e)] * (q - mesh_->nodeLattice[t[0]].cast<double>());
      const double w0 = 1.0 - w.sum();
      const double m = std::min({w0, w.x(), w.y(), w.z()});
      // Inside (up to round-off): the lowest-numbered such element wins, as in fillBandFromMesh.
      constexpr double tol = -1e-9;
      const bool inside = m >= tol;
      if ((inside && (!found || e < best.element)) || (!found && m > bestMin)) {
        if (inside) found = true;
        bestMin = m;
        best.element = e;
        best.weights = {w0, w.x(), w.y(), w.z()};
      }
    }
  };
  bool found = false;
  scanBin(c.x(), c.y(), c.z(), found);
  if (found) return best;
  // Outside every element of its own bin: look in rings of bins around it for the least-outside one.
  for (int r = 1; r <= searchBins && !found; ++r)
    for (int z = c.z() - r; z <= c.z() + r; ++z)
      for (int y = c.y() - r; y <= c.y() + r; ++y)
        for (int x = c.x() - r; x <= c.x() + r; ++x)
          if (std::max({std::abs(x - c.x()), std::abs(y - c.y()), std::abs(z - c.z())}) == r) scanBin(x, y, z, found);
  return best;
}

}  // namespace mb
