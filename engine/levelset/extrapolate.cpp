#include "engine/levelset/extrapolate.h"

#include <algorithm>
#include <cmath>

#include "engine/core/parallel.h"

namespace mb {

namespace {

constexpr std::uint8_t kKnown = 1;     // valid from the start: a source of the extension
constexpr std::uint8_t kExtended = 2;  // written by the extension

/// The extension proper, on any grid of samples (cells, or the faces of one axis): `done` holds kKnown for
/// the given samples and 0 elsewhere; samples of phi with 0 < |phi| <= band that are not known are written
/// in order of increasing |phi| (marked kExtended). `inside` says which sign of phi is the known side; a
/// known sample may also lie on the other side (faces of a liquid cell reach half a cell into the air):
/// such a sample is used as an ordinary upwind neighbour at its own position. See extrapolateField().
std::size_t extendFromKnown(const int dims[3], const float* p, bool inside, double h, float band, std::uint8_t* done,
                            float* v, std::vector<std::pair<float, std::uint32_t>>& order) {
  const int nx = dims[0], ny = dims[1];
  const std::size_t total = std::size_t(dims[0]) * std::size_t(dims[1]) * std::size_t(dims[2]);
  // The known side of the interface (the sign of phi), which may differ from the known mask for faces.
  auto knownSide = [&](std::size_t i) { return inside ? p[i] <= 0.f : p[i] > 0.f; };
  order.clear();
  for (std::size_t i = 0; i < total; ++i)
    if (!done[i] && std::abs(p[i]) <= band) order.emplace_back(std::abs(p[i]), std::uint32_t(i));
  // Increasing distance from the interface, ties by index: the upwind neighbours of a cell (smaller |phi|)
  // are final before it is visited, and the order never depends on threads.
  std::sort(order.begin(), order.end());

  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * std::size_t(ny);
  const std::size_t strides[3] = {1, sy, sz};
  std::size_t written = 0;
  for (const auto& [dc, idx32] : order) {
    const std::size_t idx = idx32;
    const int ijk[3] = {int(idx % sy), int((idx / sy) % std::size_t(ny)), int(idx / sz)};
    double wsum = 0, qsum = 0;
    double onSum = 0;  // for a cell exactly on the interface: the average of the crossing values
    int onCount = 0;
    for (int a = 0; a < 3; ++a) {
      const int n = dims[a], c = ijk[a];
      const std::size_t s = strides[a];
      // Best upwind sample on this axis: (weight, value).
      double bw = 0, bq = 0;
      for (int sgn = -1; sgn <= 1; sgn += 2) {
        if ((sgn < 0 && c == 0) || (sgn > 0 && c == n - 1)) continue;
        const std::size_t nb = sgn < 0 ? idx - s : idx + s;
        const double dn = std::abs(double(p[nb]));
        if (done[nb] == kKnown && knownSide(nb)) {
          // The interface crosses this edge at the linear zero of phi, t dx from nb toward c; q there by
          // linear extrapolation from nb and the known cell behind it (exact for linear q).
          const double t = dn / (dn + double(dc) + 1e-300);
          double qi = v[nb];
          const int c2 = c + 2 * sgn;
          if (c2 >= 0 && c2 < n) {
            const std::size_t nb2 = sgn < 0 ? nb - s : nb + s;
            if (done[nb2] == kKnown) qi += t * (double(v[nb]) - double(v[nb2]));
          }
          if (dc == 0.f) { onSum += qi; ++onCount; continue; }
          const double hc = std::max((1.0 - t) * h, 1e-6 * h);  // distance from c to the crossing
          const double w = double(dc) / (hc * hc);
          if (w > bw) { bw = w; bq = qi; }
        } else if (done[nb] && dn < double(dc)) {
          const double w = (double(dc) - dn) / (h * h);
          if (w > bw) { bw = w; bq = v[nb]; }
        }
      }
      wsum += bw;
      qsum += bw * bq;
    }
    double out;
    if (onCount > 0) {
      out = onSum / onCount;
    } else if (wsum > 0) {
      out = qsum / wsum;
    } else {
      // No upwind neighbour (a local minimum of |phi| in the band, e.g. a cell surrounded by ties): the
      // mean of whatever neighbours are final; if none, the cell stays as it was.
      double s = 0;
      int cnt = 0;
      for (int a = 0; a < 3; ++a)
        for (int sgn = -1; sgn <= 1; sgn += 2) {
          const int c = ijk[a] + sgn;
          if (c < 0 || c >= dims[a]) continue;
          const std::size_t nb = sgn < 0 ? idx - strides[a] : idx + strides[a];
          if (done[nb]) { s += v[nb]; ++cnt; }
        }
      if (cnt == 0) continue;
      out = s / cnt;
    }
    v[idx] = float(out);
    done[idx] = kExtended;
    ++written;
  }
  return written;
}

}  // namespace

std::size_t extrapolateField(const GridShape& g, const Array3f& phi, KnownSide known, int bandCells, Array3f& q,
                             ExtrapolationWorkspace& ws) {
  const int nx = phi.nx, ny = phi.ny, nz = phi.nz;
  if (phi.size() == 0 || !q.sameShape(phi)) return 0;
  if (ws.done.nx != nx || ws.done.ny != ny || ws.done.nz != nz) ws.done.resize(nx, ny, nz);
  const bool inside = known == KnownSide::Inside;
  const float* p = phi.ptr();
  std::uint8_t* done = ws.done.ptr();
  const float band = float(std::max(bandCells, 1) * g.dx);
  parallelBlocks(phi.size(), std::size_t(1) << 16, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) done[i] = (inside ? p[i] <= 0.f : p[i] > 0.f) ? kKnown : 0;
  });
  const int dims[3] = {nx, ny, nz};
  return extendFromKnown(dims, p, inside, g.dx, band, done, q.ptr(), ws.order);
}

namespace {

/// phi at the faces of one axis (the mean of the two cells; a boundary face takes its one cell's value) and
/// the known mask (a face of at least one liquid cell, phi < 0).
template <int axis>
void sampleFacePhi(const Array3f& phi, Array3f& facePhi, Array3u8& done) {
  const int nx = phi.nx, ny = phi.ny, nz = phi.nz;
  const int fx = nx + (axis == 0), fy = ny + (axis == 1), fz = nz + (axis == 2);
  if (!(facePhi.nx == fx && facePhi.ny == fy && facePhi.nz == fz && facePhi.size() == std::size_t(fx) * fy * fz))
    facePhi.resize(fx, fy, fz);
  if (!(done.nx == fx && done.ny == fy && done.nz == fz && done.size() == facePhi.size())) done.resize(fx, fy, fz);
  const int n = axis == 0 ? nx : (axis == 1 ? ny : nz);
  const std::size_t step = axis == 0 ? 1 : (axis == 1 ? std::size_t(nx) : std::size_t(nx) * ny);
  const float* p = phi.ptr();
  float* fp = facePhi.ptr();
  std::uint8_t* d = done.ptr();
  parallelBlocks(std::size_t(fy) * fz, std::max<std::size_t>(1, 16384 / std::size_t(fx)),
                 [&](std::size_t r0, std::size_t r1) {
    for (std::size_t r = r0; r < r1; ++r) {
      const int j = int(r % std::size_t(fy)), k = int(r / std::size_t(fy));
      for (int i = 0; i < fx; ++i) {
        const int a = axis == 0 ? i : (axis == 1 ? j : k);
        const std::size_t f = r * std::size_t(fx) + std::size_t(i);
        // Cell on the high side is (i,j,k) itself (when a < n), on the low side one step back.
        const std::size_t hiCell = std::size_t(i) + std::size_t(nx) * (std::size_t(j) + std::size_t(ny) * std::size_t(k));
        const float lo = a > 0 ? p[hiCell - step] : 0.f, hi = a < n ? p[hiCell] : 0.f;
        float value;
        bool liquid;
        if (a == 0) { value = hi; liquid = hi < 0.f; }
        else if (a == n) { value = lo; liquid = lo < 0.f; }
        else { value = 0.5f * (lo + hi); liquid = lo < 0.f || hi < 0.f; }
        fp[f] = value;
        d[f] = liquid ? kKnown : 0;
      }
    }
  });
}

template <int axis>
std::size_t extrapolateFaces(const GridShape& g, const Array3f& phi, int bandCells, Array3f& vel,
                             MacExtrapolationWorkspace& ws) {
  Array3f& fp = ws.facePhi[axis];
  Array3u8& done = ws.done[axis];
  sampleFacePhi<axis>(phi, fp, done);
  if (!vel.sameShape(fp)) return 0;
  const int dims[3] = {fp.nx, fp.ny, fp.nz};
  const float band = float(std::max(bandCells, 1) * g.dx);
  return extendFromKnown(dims, fp.ptr(), true, g.dx, band, done.ptr(), vel.ptr(), ws.order);
}

}  // namespace

std::size_t extrapolateMacVelocity(const GridShape& g, const Array3f& phi, int bandCells, Array3f& u, Array3f& v,
                                   Array3f& w, MacExtrapolationWorkspace& ws) {
  if (phi.size() == 0) return 0;
  return extrapolateFaces<0>(g, phi, bandCells, u, ws) + extrapolateFaces<1>(g, phi, bandCells, v, ws) +
         extrapolateFaces<2>(g, phi, bandCells, w, ws);
}

}  // namespace mb

namespace mb {

std::size_t extendIntoCells(const GridShape& g, const Array3u8& kinds, std::uint8_t target, float limit, Array3f& q,
                            CellExtensionWorkspace& ws, const Array3u8* constantCells) {
  const std::size_t total = g.cellCount();
  if (kinds.size() != total || q.size() != total) return 0;
  const std::size_t sy = std::size_t(g.nx), sz = sy * std::size_t(g.ny);
  if (ws.state.nx != g.nx || ws.state.ny != g.ny || ws.state.nz != g.nz || ws.state.size() != total)
    ws.state.resize(g.nx, g.ny, g.nz);
  const std::uint8_t* kind = kinds.ptr();
  const std::uint8_t* flat = constantCells && constantCells->size() == total ? constantCells->ptr() : nullptr;
  std::uint8_t* st = ws.state.ptr();
  const std::size_t dims[3] = {sy, std::size_t(g.ny), std::size_t(g.nz)}, strides[3] = {1, sy, sz};
  // Visits the face neighbours of cell idx inside the grid: fn(neighbour, the cell beyond it or -1).
  auto forNeighbours = [&](std::size_t idx, auto&& fn) {
    const std::size_t ijk[3] = {idx % sy, (idx / sy) % std::size_t(g.ny), idx / sz};
    for (int a = 0; a < 3; ++a) {
      const std::size_t s = strides[a];
      if (ijk[a] > 0) fn(idx - s, ijk[a] > 1 ? std::ptrdiff_t(idx - 2 * s) : std::ptrdiff_t(-1));
      if (ijk[a] + 1 < dims[a]) fn(idx + s, ijk[a] + 2 < dims[a] ? std::ptrdiff_t(idx + 2 * s) : std::ptrdiff_t(-1));
    }
  };
  ws.layer.clear();
  for (std::size_t c = 0; c < total; ++c) st[c] = kind[c] == target ? 0 : 1;
  for (std::size_t c = 0; c < total; ++c) {
    if (st[c] != 0) continue;
    bool touches = false;
    forNeighbours(c, [&](std::size_t nb, std::ptrdiff_t) { touches = touches || st[nb] == 1; });
    if (touches) ws.layer.push_back(std::uint32_t(c));
  }
  for (const std::uint32_t c : ws.layer) st[c] = 2;
  float* v = q.ptr();
  std::size_t written = 0;
  while (!ws.layer.empty()) {
    ws.values.resize(ws.layer.size());
    parallelBlocks(ws.layer.size(), 256, [&](std::size_t b, std::size_t e) {
      for (std::size_t n = b; n < e; ++n) {
        double sum = 0;
        int count = 0;
        // Linear along each axis where two cells are known (a plane is continued exactly, so a level set
        // stays a distance and its gradient does not vanish at the region's wall), else constant.
        const bool linear = !(flat && flat[ws.layer[n]]);
        forNeighbours(ws.layer[n], [&](std::size_t nb, std::ptrdiff_t beyond) {
          if (st[nb] != 1) return;
          sum += linear && beyond >= 0 && st[beyond] == 1 ? 2.0 * v[nb] - v[beyond] : double(v[nb]);
          ++count;
        });
        ws.values[n] = float(std::clamp(sum / count, -double(limit), double(limit)));
      }
    });
    ws.next.clear();
    for (std::size_t n = 0; n < ws.layer.size(); ++n) {
      v[ws.layer[n]] = ws.values[n];
      st[ws.layer[n]] = 1;
    }
    for (const std::uint32_t c : ws.layer)
      forNeighbours(c, [&](std::size_t nb, std::ptrdiff_t) {
        if (st[nb] == 0) { st[nb] = 2; ws.next.push_back(std::uint32_t(nb)); }
      });
    written += ws.layer.size();
    std::sort(ws.next.begin(), ws.next.end());
    std::swap(ws.layer, ws.next);
  }
  return written;
}

}  // namespace mb
