#pragma once
/// \file
/// Trilinear sampling of grid arrays at arbitrary points, shared by advection, the node-based velocity
/// update and anything else that reads a field between its samples.
///
/// Positions here are in *cell-index units*: X = (p - origin) / dx, so cell (i,j,k) spans [i, i+1] per
/// axis and the domain is the box [0,nx] x [0,ny] x [0,nz]. An array's sample (i,j,k) sits at
/// (i,j,k) + offset: offset 0.5 on every axis for cell-centred arrays, 0 for nodes, (0, .5, .5) for
/// x-faces, (.5, 0, .5) for y-faces and (.5, .5, 0) for z-faces. Working in index units keeps the
/// inner loops free of origin/dx arithmetic; float is ample for index coordinates below ~10^4.
#include <algorithm>
#include <cstddef>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"

namespace mb {

/// The shape of a sampled array and where its samples sit (see the file comment).
struct SampleLayout {
  int nx = 0, ny = 0, nz = 0;
  float ox = 0, oy = 0, oz = 0;

  static SampleLayout of(const Array3f& a, float ox, float oy, float oz) {
    return SampleLayout{a.nx, a.ny, a.nz, ox, oy, oz};
  }
  static SampleLayout cells(const Array3f& a) { return of(a, 0.5f, 0.5f, 0.5f); }
  static SampleLayout nodes(const Array3f& a) { return of(a, 0.f, 0.f, 0.f); }
  static SampleLayout xFaces(const Array3f& a) { return of(a, 0.f, 0.5f, 0.5f); }
  static SampleLayout yFaces(const Array3f& a) { return of(a, 0.5f, 0.f, 0.5f); }
  static SampleLayout zFaces(const Array3f& a) { return of(a, 0.5f, 0.5f, 0.f); }
};

/// The 8 corners and weights of one trilinear stencil. Computed once and applied to any number of
/// arrays that share the layout (e.g. the three node velocity components).
struct Trilinear {
  std::size_t base = 0;                 ///< linear index of the lower corner
  std::size_t sx = 0, sy = 0, sz = 0;   ///< index steps to the upper corner per axis (0 on a 1-wide axis)
  float fx = 0, fy = 0, fz = 0;         ///< fractional position in [0,1] per axis
};

namespace detail {
/// One axis of the stencil: clamps g into the sample range [0, n-1] (constant extrapolation beyond
/// the outermost samples) and splits it into a lower index and a fraction.
inline void trilinearAxis(float g, int n, int& i0, float& f, std::size_t& step, std::size_t stride) {
  if (n <= 1) { i0 = 0; f = 0.f; step = 0; return; }
  g = std::clamp(g, 0.f, float(n - 1));
  i0 = std::min(int(g), n - 2);  // g >= 0, so truncation is floor
  f = g - float(i0);
  step = stride;
}
}  // namespace detail

/// Stencil for the point X (cell-index units) in an array of layout l. The point is clamped into the
/// box spanned by the array's samples.
inline Trilinear trilinearAt(const SampleLayout& l, float x, float y, float z) {
  Trilinear t;
  int i, j, k;
  const std::size_t strideY = std::size_t(l.nx), strideZ = std::size_t(l.nx) * std::size_t(l.ny);
  detail::trilinearAxis(x - l.ox, l.nx, i, t.fx, t.sx, 1);
  detail::trilinearAxis(y - l.oy, l.ny, j, t.fy, t.sy, strideY);
  detail::trilinearAxis(z - l.oz, l.nz, k, t.fz, t.sz, strideZ);
  t.base = std::size_t(i) + strideY * std::size_t(j) + strideZ * std::size_t(k);
  return t;
}

/// Applies a stencil to an array. Written as nested lerps a + f (b - a), so a constant field is
/// reproduced exactly (no rounding): uniform fields stay bit-for-bit uniform.
inline float applyTrilinear(const float* d, const Trilinear& t) {
  const float* p = d + t.base;
  const float c00 = p[0] + t.fx * (p[t.sx] - p[0]);
  const float c10 = p[t.sy] + t.fx * (p[t.sy + t.sx] - p[t.sy]);
  const float c01 = p[t.sz] + t.fx * (p[t.sz + t.sx] - p[t.sz]);
  const float c11 = p[t.sz + t.sy] + t.fx * (p[t.sz + t.sy + t.sx] - p[t.sz + t.sy]);
  const float c0 = c00 + t.fy * (c10 - c00);
  const float c1 = c01 + t.fy * (c11 - c01);
  return c0 + t.fz * (c1 - c0);
}

/// Like applyTrilinear, and also returns the min and max of the 8 corner values (the MacCormack
/// limiter's bounds, Selle et al. 2008 section 4).
inline float applyTrilinearMinMax(const float* d, const Trilinear& t, float& lo, float& hi) {
  const float* p = d + t.base;
  const float v[8] = {p[0],         p[t.sx],         p[t.sy],         p[t.sy + t.sx],
                      p[t.sz],      p[t.sz + t.sx],  p[t.sz + t.sy],  p[t.sz + t.sy + t.sx]};
  lo = std::min({v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7]});
  hi = std::max({v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7]});
  const float c00 = v[0] + t.fx * (v[1] - v[0]);
  const float c10 = v[2] + t.fx * (v[3] - v[2]);
  const float c01 = v[4] + t.fx * (v[5] - v[4]);
  const float c11 = v[6] + t.fx * (v[7] - v[6]);
  const float c0 = c00 + t.fy * (c10 - c00);
  const float c1 = c01 + t.fy * (c11 - c01);
  return c0 + t.fz * (c1 - c0);
}

/// Trilinear sample of array a (layout l) at X in cell-index units, clamped into the sample box.
inline float sampleIndex(const Array3f& a, const SampleLayout& l, float x, float y, float z) {
  return applyTrilinear(a.ptr(), trilinearAt(l, x, y, z));
}

namespace detail {
/// One axis of sampleCentresContinued: X in cell-index units (cell i's centre at i + 1/2), lower centre
/// i0 in [0, n-2] and a fraction in [-1/2, 3/2] (beyond [0, 1] within half a cell of the boundary).
inline void continuedCentreAxis(float X, int n, int& i0, float& f, std::size_t& step, std::size_t stride) {
  if (n <= 1) { i0 = 0; f = 0.f; step = 0; return; }
  const float gc = std::min(std::max(X - 0.5f, -0.5f), float(n) - 0.5f);
  i0 = std::clamp(int(std::floor(gc)), 0, n - 2);
  f = gc - float(i0);
  step = stride;
}
}  // namespace detail

/// Trilinear sample of a cell-centred array at X (cell-index units, the domain [0, n]): between the
/// outermost centres and the boundary the last two samples are continued linearly, not held constant.
/// The liquid's level set near a wall (a film thinner than half a cell has its surface there).
inline float sampleCentresContinued(const Array3f& a, float x, float y, float z) {
  Trilinear t;
  int i, j, k;
  const std::size_t sy = std::size_t(a.nx), sz = std::size_t(a.nx) * std::size_t(a.ny);
  detail::continuedCentreAxis(x, a.nx, i, t.fx, t.sx, 1);
  detail::continuedCentreAxis(y, a.ny, j, t.fy, t.sy, sy);
  detail::continuedCentreAxis(z, a.nz, k, t.fz, t.sz, sz);
  t.base = std::size_t(i) + sy * std::size_t(j) + sz * std::size_t(k);
  return applyTrilinear(a.ptr(), t);
}

/// World position -> cell-index units.
inline Vec3d toIndexSpace(const GridShape& g, const Vec3d& p) { return (p - g.origin) / g.dx; }

/// Trilinear sample of a cell-centred array at a world point (clamped to the cell-centre box).
inline float sampleCells(const GridShape& g, const Array3f& a, const Vec3d& p) {
  const Vec3d x = toIndexSpace(g, p);
  return sampleIndex(a, SampleLayout::cells(a), float(x.x()), float(x.y()), float(x.z()));
}

/// Trilinear sample of a node array at a world point (clamped to the domain box).
inline float sampleNodes(const GridShape& g, const Array3f& a, const Vec3d& p) {
  const Vec3d x = toIndexSpace(g, p);
  return sampleIndex(a, SampleLayout::nodes(a), float(x.x()), float(x.y()), float(x.z()));
}

/// The MAC velocity at a world point: each component trilinear on its own faces, clamped to the box
/// spanned by that component's faces (so the velocity is extrapolated with zero gradient outside).
inline Vec3d sampleMacVelocity(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w,
                               const Vec3d& p) {
  const Vec3d x = toIndexSpace(g, p);
  const float X = float(x.x()), Y = float(x.y()), Z = float(x.z());
  return Vec3d(sampleIndex(u, SampleLayout::xFaces(u), X, Y, Z), sampleIndex(v, SampleLayout::yFaces(v), X, Y, Z),
               sampleIndex(w, SampleLayout::zFaces(w), X, Y, Z));
}

}  // namespace mb
