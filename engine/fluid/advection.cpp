#include "engine/fluid/advection.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#if defined(__x86_64__) && defined(__GNUC__) && !defined(MB_NO_SIMD)
#include <immintrin.h>
#endif

#include "engine/core/parallel.h"
#include "engine/grid/mask.h"
#include "engine/grid/interpolate.h"

namespace mb {

namespace {

/// One axis of a trilinear stencil (same clamping as engine/grid/interpolate.h's trilinearAt).
struct Axis {
  int i;
  float f;
  int step;  // 0 on a 1-wide axis, else 1
};

[[gnu::always_inline]] inline Axis axisAt(float g, int n) {
  if (n <= 1) return Axis{0, 0.f, 0};
  g = std::clamp(g, 0.f, float(n - 1));
  const int i = std::min(int(g), n - 2);
  return Axis{i, g - float(i), 1};
}

[[gnu::always_inline]] inline float lerp3(const float* d, const Axis& ax, const Axis& ay, const Axis& az,
                                          std::size_t sy, std::size_t sz) {
  Trilinear t;
  t.base = std::size_t(ax.i) + sy * std::size_t(ay.i) + sz * std::size_t(az.i);
  t.sx = std::size_t(ax.step);
  t.sy = ay.step ? sy : 0;
  t.sz = az.step ? sz : 0;
  t.fx = ax.f; t.fy = ay.f; t.fz = az.f;
  return applyTrilinear(d, t);
}

/// The MAC velocity in cells per unit of the trace's time step (samples pre-scaled by dt/dx). The three
/// components share the per-axis stencils: each axis needs only a face-aligned (offset 0) and a
/// cell-aligned (offset 0.5) split, instead of one per component and axis.
struct MacTracer {
  const float *pu, *pv, *pw;
  int nx, ny, nz;
  std::size_t uy, uz, vy, vz, wy, wz;
  float s;

  MacTracer(const Array3f& u, const Array3f& v, const Array3f& w, float dtOverDx)
      : pu(u.ptr()), pv(v.ptr()), pw(w.ptr()), nx(v.nx), ny(u.ny), nz(u.nz),
        uy(std::size_t(u.nx)), uz(std::size_t(u.nx) * u.ny), vy(std::size_t(v.nx)), vz(std::size_t(v.nx) * v.ny),
        wy(std::size_t(w.nx)), wz(std::size_t(w.nx) * w.ny), s(dtOverDx) {}

  [[gnu::always_inline]] void displacement(float x, float y, float z, float& dx, float& dy, float& dz) const {
    const Axis xf = axisAt(x, nx + 1), xc = axisAt(x - 0.5f, nx);
    const Axis yf = axisAt(y, ny + 1), yc = axisAt(y - 0.5f, ny);
    const Axis zf = axisAt(z, nz + 1), zc = axisAt(z - 0.5f, nz);
    dx = s * lerp3(pu, xf, yc, zc, uy, uz);
    dy = s * lerp3(pv, xc, yf, zc, vy, vz);
    dz = s * lerp3(pw, xc, yc, zf, wy, wz);
  }

  /// The displacement at the centre of cell (i,j,k): the mean of the two faces per component.
  [[gnu::always_inline]] void displacementAtCell(int i, int j, int k, float& dx, float& dy, float& dz) const {
    const float* a = pu + (std::size_t(i) + uy * j + uz * k);
    const float* b = pv + (std::size_t(i) + vy * j + vz * k);
    const float* c = pw + (std::size_t(i) + wy * j + wz * k);
    dx = s * (a[0] + 0.5f * (a[1] - a[0]));
    dy = s * (b[0] + 0.5f * (b[vy] - b[0]));
    dz = s * (c[0] + 0.5f * (c[wz] - c[0]));
  }

  /// RK2 midpoint: X + d(X + d(X)/2), with d = s * u.
  [[gnu::always_inline]] void trace(float& x, float& y, float& z) const {
    float ax, ay, az;
    displacement(x, y, z, ax, ay, az);
    float bx, by, bz;
    displacement(x + 0.5f * ax, y + 0.5f * ay, z + 0.5f * az, bx, by, bz);
    x += bx; y += by; z += bz;
  }

  /// trace() from the centre of cell (i,j,k), whose first stage needs no stencil.
  [[gnu::always_inline]] void traceFromCell(int i, int j, int k, float& x, float& y, float& z) const {
    float ax, ay, az;
    displacementAtCell(i, j, k, ax, ay, az);
    float bx, by, bz;
    x = float(i) + 0.5f; y = float(j) + 0.5f; z = float(k) + 0.5f;
    displacement(x + 0.5f * ax, y + 0.5f * ay, z + 0.5f * az, bx, by, bz);
    x += bx; y += by; z += bz;
  }
};

/// The domain box in cell-index units, for the outside test.
struct DomainBox {
  float hx, hy, hz;
  bool outside(float x, float y, float z) const {
    return !(x >= 0.f && x <= hx && y >= 0.f && y <= hy && z >= 0.f && z <= hz);
  }
};

/// Grain for z-slab loops: one slab per task keeps both cores busy down to small grids.
constexpr std::size_t kSlabGrain = 1;

#if defined(__x86_64__) && defined(__GNUC__) && !defined(MB_NO_SIMD)
// An AVX2 version of the cell-centred semi-Lagrangian row loop: 8 cells at a time, the trilinear corners
// fetched with gathers. It performs exactly the scalar path's float operations in the same order (no FMA:
// the target enables AVX2 only and ISO C++ mode keeps fp-contract off), so both paths give the same
// bits; it is chosen at run time when the CPU has AVX2 (the build targets plain x86-64). -DMB_NO_SIMD
// compiles it out.
#define MB_ADVECTION_AVX2 1

struct AxisV {
  __m256i i;
  __m256 f;
};

[[gnu::target("avx2"), gnu::always_inline]] inline AxisV axisV(__m256 g, float hi, int imax) {
  g = _mm256_min_ps(_mm256_max_ps(g, _mm256_setzero_ps()), _mm256_set1_ps(hi));
  const __m256i i = _mm256_min_epi32(_mm256_cvttps_epi32(g), _mm256_set1_epi32(imax));
  return AxisV{i, _mm256_sub_ps(g, _mm256_cvtepi32_ps(i))};
}

#define MB_GATHER(p, idx) _mm256_i32gather_ps((p), (idx), 4)
#define MB_LERP(a, b, f) _mm256_add_ps((a), _mm256_mul_ps((f), _mm256_sub_ps((b), (a))))

/// The linear index of the stencils' lower corners.
[[gnu::target("avx2"), gnu::always_inline]] inline __m256i baseV(const AxisV& ax, const AxisV& ay, const AxisV& az,
                                                                int sy, int sz) {
  return _mm256_add_epi32(ax.i, _mm256_add_epi32(_mm256_mullo_epi32(ay.i, _mm256_set1_epi32(sy)),
                                                 _mm256_mullo_epi32(az.i, _mm256_set1_epi32(sz))));
}

/// The corner pairs (p[b], p[b + 1]) of 8 stencils fetched as 64-bit elements: two 4-lane gathers move half
/// the elements of two 8-lane float gathers, and gathers cost per element. pairIndex orders the lanes so
/// that the de-interleaving shuffles put them back in natural order.
struct PairIndex {
  __m128i lo, hi;
};
[[gnu::target("avx2"), gnu::always_inline]] inline PairIndex pairIndex(__m256i b) {
  b = _mm256_permutevar8x32_epi32(b, _mm256_setr_epi32(0, 1, 4, 5, 2, 3, 6, 7));
  return PairIndex{_mm256_castsi256_si128(b), _mm256_extracti128_si256(b, 1)};
}
[[gnu::target("avx2"), gnu::always_inline]] inline void gatherPair(const float* p, const PairIndex& ix, __m256& a,
                                                                  __m256& b) {
  const __m256 g0 = _mm256_castpd_ps(_mm256_i32gather_pd(reinterpret_cast<const double*>(p), ix.lo, 4));
  const __m256 g1 = _mm256_castpd_ps(_mm256_i32gather_pd(reinterpret_cast<const double*>(p), ix.hi, 4));
  a = _mm256_shuffle_ps(g0, g1, _MM_SHUFFLE(2, 0, 2, 0));
  b = _mm256_shuffle_ps(g0, g1, _MM_SHUFFLE(3, 1, 3, 1));
}

/// Trilinear samples of p at the stencils with lower corners b (one index vector serves every array that
/// shares the layout).
[[gnu::target("avx2"), gnu::always_inline]] inline __m256 lerp3At(const float* p, const PairIndex& ix, __m256 fx,
                                                                 __m256 fy, __m256 fz, int sy, int sz) {
  __m256 a, b;
  gatherPair(p, ix, a, b);
  const __m256 c00 = MB_LERP(a, b, fx);
  gatherPair(p + sy, ix, a, b);
  const __m256 c10 = MB_LERP(a, b, fx);
  gatherPair(p + sz, ix, a, b);
  const __m256 c01 = MB_LERP(a, b, fx);
  gatherPair(p + sz + sy, ix, a, b);
  const __m256 c11 = MB_LERP(a, b, fx);
  const __m256 c0 = MB_LERP(c00, c10, fy);
  const __m256 c1 = MB_LERP(c01, c11, fy);
  return MB_LERP(c0, c1, fz);
}
[[gnu::target("avx2"), gnu::always_inline]] inline __m256 lerp3At(const float* p, __m256i b, __m256 fx, __m256 fy,
                                                                 __m256 fz, int sy, int sz) {
  return lerp3At(p, pairIndex(b), fx, fy, fz, sy, sz);
}

[[gnu::target("avx2"), gnu::always_inline]] inline __m256 lerp3V(const float* p, const AxisV& ax, const AxisV& ay,
                                                                const AxisV& az, int sy, int sz) {
  return lerp3At(p, baseV(ax, ay, az, sy, sz), ax.f, ay.f, az.f, sy, sz);
}

/// The RK2 trace of 8 cell centres (i..i+7, j, k) through the tracer (MacTracer::traceFromCell).
[[gnu::target("avx2"), gnu::always_inline]] inline void traceCellsV(const MacTracer& t, int i, int j, int k,
                                                                   __m256& x, __m256& y, __m256& z) {
  const int nx = t.nx, ny = t.ny, nz = t.nz;
  const int uy = int(t.uy), uz = int(t.uz), vy = int(t.vy), vz = int(t.vz), wy = int(t.wy), wz = int(t.wz);
  const __m256 s = _mm256_set1_ps(t.s), half = _mm256_set1_ps(0.5f);
  const __m256 x0 = _mm256_add_ps(_mm256_set1_ps(float(i)),
                                  _mm256_setr_ps(0.5f, 1.5f, 2.5f, 3.5f, 4.5f, 5.5f, 6.5f, 7.5f));
  const __m256 y0 = _mm256_set1_ps(float(j) + 0.5f), z0 = _mm256_set1_ps(float(k) + 0.5f);
  // First RK2 stage at the cell centre: mean of the two faces per component.
  const float* a = t.pu + (i + uy * j + uz * k);
  const float* b = t.pv + (i + vy * j + vz * k);
  const float* c = t.pw + (i + wy * j + wz * k);
  const __m256 ax = _mm256_mul_ps(s, MB_LERP(_mm256_loadu_ps(a), _mm256_loadu_ps(a + 1), half));
  const __m256 ay = _mm256_mul_ps(s, MB_LERP(_mm256_loadu_ps(b), _mm256_loadu_ps(b + vy), half));
  const __m256 az = _mm256_mul_ps(s, MB_LERP(_mm256_loadu_ps(c), _mm256_loadu_ps(c + wz), half));
  const __m256 xm = _mm256_add_ps(x0, _mm256_mul_ps(half, ax));
  const __m256 ym = _mm256_add_ps(y0, _mm256_mul_ps(half, ay));
  const __m256 zm = _mm256_add_ps(z0, _mm256_mul_ps(half, az));
  const AxisV xf = axisV(xm, float(nx), nx - 1), xc = axisV(_mm256_sub_ps(xm, half), float(nx - 1), nx - 2);
  const AxisV yf = axisV(ym, float(ny), ny - 1), yc = axisV(_mm256_sub_ps(ym, half), float(ny - 1), ny - 2);
  const AxisV zf = axisV(zm, float(nz), nz - 1), zc = axisV(_mm256_sub_ps(zm, half), float(nz - 1), nz - 2);
  x = _mm256_add_ps(x0, _mm256_mul_ps(s, lerp3V(t.pu, xf, yc, zc, uy, uz)));
  y = _mm256_add_ps(y0, _mm256_mul_ps(s, lerp3V(t.pv, xc, yf, zc, vy, vz)));
  z = _mm256_add_ps(z0, _mm256_mul_ps(s, lerp3V(t.pw, xc, yc, zf, wy, wz)));
}

/// All-ones lanes where X is inside the domain box (written like DomainBox::outside, NaN is outside).
[[gnu::target("avx2"), gnu::always_inline]] inline __m256 insideV(const DomainBox& box, __m256 x, __m256 y, __m256 z) {
  const __m256 zero = _mm256_setzero_ps();
  __m256 in = _mm256_and_ps(_mm256_cmp_ps(x, zero, _CMP_GE_OQ), _mm256_cmp_ps(x, _mm256_set1_ps(box.hx), _CMP_LE_OQ));
  in = _mm256_and_ps(in, _mm256_and_ps(_mm256_cmp_ps(y, zero, _CMP_GE_OQ),
                                       _mm256_cmp_ps(y, _mm256_set1_ps(box.hy), _CMP_LE_OQ)));
  return _mm256_and_ps(in, _mm256_and_ps(_mm256_cmp_ps(z, zero, _CMP_GE_OQ),
                                         _mm256_cmp_ps(z, _mm256_set1_ps(box.hz), _CMP_LE_OQ)));
}

/// Cell-layout stencil of 8 points.
struct CellStencilV {
  AxisV x, y, z;
};
[[gnu::target("avx2"), gnu::always_inline]] inline CellStencilV cellStencilV(int nx, int ny, int nz, __m256 x, __m256 y,
                                                                            __m256 z) {
  const __m256 half = _mm256_set1_ps(0.5f);
  return CellStencilV{axisV(_mm256_sub_ps(x, half), float(nx - 1), nx - 2),
                      axisV(_mm256_sub_ps(y, half), float(ny - 1), ny - 2),
                      axisV(_mm256_sub_ps(z, half), float(nz - 1), nz - 2)};
}

/// Min and max of the 8 stencil corners at lower corners b (the MacCormack limiter bounds).
[[gnu::target("avx2"), gnu::always_inline]] inline void minMax8V(const float* p, const PairIndex& ix, int sy, int sz,
                                                                __m256& lo, __m256& hi) {
  __m256 a, b;
  gatherPair(p, ix, a, b);
  lo = _mm256_min_ps(a, b);
  hi = _mm256_max_ps(a, b);
  const int off[3] = {sy, sz, sz + sy};
  for (int n = 0; n < 3; ++n) {
    gatherPair(p + off[n], ix, a, b);
    lo = _mm256_min_ps(lo, _mm256_min_ps(a, b));
    hi = _mm256_max_ps(hi, _mm256_max_ps(a, b));
  }
}
#endif

/// The fields of one advectCellScalars call as raw pointers (at most kMaxFields).
constexpr int kMaxFields = 8;
struct FieldSet {
  int n = 0;
  const float* q[kMaxFields];
  float* hat[kMaxFields];  // the semi-Lagrangian pass's destination (out for SL, scratch for MacCormack)
  float* out[kMaxFields];
  float outside[kMaxFields];
};

/// The departure-point buffers (null when not kept).
struct DepartureRows {
  float *x = nullptr, *y = nullptr, *z = nullptr;
};

/// Trilinear stencil from three axes (lerp3's stencil, for applyTrilinearMinMax).
[[gnu::always_inline]] inline Trilinear stencilOf(const Axis& ax, const Axis& ay, const Axis& az, std::size_t sy,
                                                  std::size_t sz) {
  Trilinear t;
  t.base = std::size_t(ax.i) + sy * std::size_t(ay.i) + sz * std::size_t(az.i);
  t.sx = std::size_t(ax.step);
  t.sy = ay.step ? sy : 0;
  t.sz = az.step ? sz : 0;
  t.fx = ax.f; t.fy = ay.f; t.fz = az.f;
  return t;
}

#ifdef MB_ADVECTION_AVX2
/// The semi-Lagrangian pass for cells [0, 8 * floor(nx / 8)) of row (j, k), all fields from one backtrace;
/// `row` is the linear index of cell (0, j, k). Returns how many cells were done.
[[gnu::target("avx2")]] int slRowAvx2(const MacTracer& t, const FieldSet& fs, int qy, int qz, const DomainBox& box,
                                      int j, int k, std::size_t row, const DepartureRows& dep) {
  const int end = t.nx - t.nx % 8;
  for (int i = 0; i < end; i += 8) {
    __m256 x, y, z;
    traceCellsV(t, i, j, k, x, y, z);
    if (dep.x) {
      _mm256_storeu_ps(dep.x + row + i, x);
      _mm256_storeu_ps(dep.y + row + i, y);
      _mm256_storeu_ps(dep.z + row + i, z);
    }
    const __m256 in = insideV(box, x, y, z);
    const CellStencilV c = cellStencilV(t.nx, t.ny, t.nz, x, y, z);
    const PairIndex b = pairIndex(baseV(c.x, c.y, c.z, qy, qz));
    for (int f = 0; f < fs.n; ++f) {
      const __m256 val = lerp3At(fs.q[f], b, c.x.f, c.y.f, c.z.f, qy, qz);
      _mm256_storeu_ps(fs.hat[f] + row + i, _mm256_blendv_ps(_mm256_set1_ps(fs.outside[f]), val, in));
    }
  }
  return end;
}

/// MacCormack's second pass (see advectField) for cells [0, 8 * floor(nx / 8)) of row (j, k), all fields
/// from one forward trace (and the stored backtrace when dep is given).
[[gnu::target("avx2")]] int macCormackRowAvx2(const MacTracer& back, const MacTracer& fwd, const FieldSet& fs, int qy,
                                              int qz, const DomainBox& box, int j, int k, std::size_t row,
                                              const DepartureRows& dep) {
  const int nx = back.nx, ny = back.ny, nz = back.nz;
  const int end = nx - nx % 8;
  const __m256 half = _mm256_set1_ps(0.5f);
  for (int i = 0; i < end; i += 8) {
    __m256 xb, yb, zb, xf, yf, zf;
    if (dep.x) {
      xb = _mm256_loadu_ps(dep.x + row + i);
      yb = _mm256_loadu_ps(dep.y + row + i);
      zb = _mm256_loadu_ps(dep.z + row + i);
    } else {
      traceCellsV(back, i, j, k, xb, yb, zb);
    }
    const __m256 inB = insideV(box, xb, yb, zb);
    const CellStencilV cb = cellStencilV(nx, ny, nz, xb, yb, zb);
    const PairIndex ib = pairIndex(baseV(cb.x, cb.y, cb.z, qy, qz));
    traceCellsV(fwd, i, j, k, xf, yf, zf);
    const __m256 inF = insideV(box, xf, yf, zf);
    const CellStencilV cf = cellStencilV(nx, ny, nz, xf, yf, zf);
    const PairIndex iF = pairIndex(baseV(cf.x, cf.y, cf.z, qy, qz));
    for (int f = 0; f < fs.n; ++f) {
      __m256 lo, hi;
      minMax8V(fs.q[f], ib, qy, qz, lo, hi);
      const __m256 qback = lerp3At(fs.hat[f], iF, cf.x.f, cf.y.f, cf.z.f, qy, qz);
      const __m256 qhat = _mm256_loadu_ps(fs.hat[f] + row + i);
      const __m256 q0 = _mm256_loadu_ps(fs.q[f] + row + i);
      const __m256 corrected = _mm256_add_ps(qhat, _mm256_mul_ps(half, _mm256_sub_ps(q0, qback)));
      const __m256 limited = _mm256_min_ps(_mm256_max_ps(corrected, lo), hi);
      const __m256 r = _mm256_blendv_ps(qhat, limited, inF);
      _mm256_storeu_ps(fs.out[f] + row + i, _mm256_blendv_ps(_mm256_set1_ps(fs.outside[f]), r, inB));
    }
  }
  return end;
}

/// The node field (three same-shaped node arrays) for the SIMD node kernels.
struct NodeField {
  const float *pu, *pv, *pw;
  int nx, ny, nz;  // node counts per axis
  int sy, sz;
};

/// RK2 trace of the 8 nodes (i..i+7, j, k) through the node field: X + ss n(X + hs n(X)), as the scalar
/// trace in advectNodeVectorField (hs = sgn s / 2, ss = sgn s).
[[gnu::target("avx2"), gnu::always_inline]] inline void traceNodesV(const NodeField& n, float hs, float ss, int i,
                                                                   int j, int k, std::size_t idx, __m256& x,
                                                                   __m256& y, __m256& z) {
  const __m256 x0 = _mm256_add_ps(_mm256_set1_ps(float(i)), _mm256_setr_ps(0.f, 1.f, 2.f, 3.f, 4.f, 5.f, 6.f, 7.f));
  const __m256 y0 = _mm256_set1_ps(float(j)), z0 = _mm256_set1_ps(float(k));
  const __m256 h = _mm256_set1_ps(hs), sv = _mm256_set1_ps(ss);
  const __m256 xm = _mm256_add_ps(x0, _mm256_mul_ps(h, _mm256_loadu_ps(n.pu + idx)));
  const __m256 ym = _mm256_add_ps(y0, _mm256_mul_ps(h, _mm256_loadu_ps(n.pv + idx)));
  const __m256 zm = _mm256_add_ps(z0, _mm256_mul_ps(h, _mm256_loadu_ps(n.pw + idx)));
  const AxisV ax = axisV(xm, float(n.nx - 1), n.nx - 2), ay = axisV(ym, float(n.ny - 1), n.ny - 2),
              az = axisV(zm, float(n.nz - 1), n.nz - 2);
  const PairIndex b = pairIndex(baseV(ax, ay, az, n.sy, n.sz));
  x = _mm256_add_ps(x0, _mm256_mul_ps(sv, lerp3At(n.pu, b, ax.f, ay.f, az.f, n.sy, n.sz)));
  y = _mm256_add_ps(y0, _mm256_mul_ps(sv, lerp3At(n.pv, b, ax.f, ay.f, az.f, n.sy, n.sz)));
  z = _mm256_add_ps(z0, _mm256_mul_ps(sv, lerp3At(n.pw, b, ax.f, ay.f, az.f, n.sy, n.sz)));
}

/// The semi-Lagrangian pass of advectNodeVectorField for nodes [0, 8 * floor(nx / 8)) of row (j, k) at
/// linear index row; stores the departure points in dep (when given). Returns how many nodes were done.
[[gnu::target("avx2")]] int nodeSlRowAvx2(const NodeField& n, float hs, float ss, int j, int k, std::size_t row,
                                          float* ou, float* ov, float* ow, float* dx, float* dy, float* dz) {
  const int end = n.nx - n.nx % 8;
  for (int i = 0; i < end; i += 8) {
    const std::size_t idx = row + std::size_t(i);
    __m256 x, y, z;
    traceNodesV(n, hs, ss, i, j, k, idx, x, y, z);
    if (dx) { _mm256_storeu_ps(dx + idx, x); _mm256_storeu_ps(dy + idx, y); _mm256_storeu_ps(dz + idx, z); }
    const AxisV ax = axisV(x, float(n.nx - 1), n.nx - 2), ay = axisV(y, float(n.ny - 1), n.ny - 2),
                az = axisV(z, float(n.nz - 1), n.nz - 2);
    const PairIndex b = pairIndex(baseV(ax, ay, az, n.sy, n.sz));
    _mm256_storeu_ps(ou + idx, lerp3At(n.pu, b, ax.f, ay.f, az.f, n.sy, n.sz));
    _mm256_storeu_ps(ov + idx, lerp3At(n.pv, b, ax.f, ay.f, az.f, n.sy, n.sz));
    _mm256_storeu_ps(ow + idx, lerp3At(n.pw, b, ax.f, ay.f, az.f, n.sy, n.sz));
  }
  return end;
}

/// MacCormack's second pass of advectNodeVectorField for nodes [0, 8 * floor(nx / 8)) of row (j, k): reads
/// the departure points from r (and overwrites them with the result), hat is the first pass's result.
[[gnu::target("avx2")]] int nodeMacCormackRowAvx2(const NodeField& n, const NodeField& hat, float hs, float ss, int j,
                                                  int k, std::size_t row, float* ru, float* rv, float* rw) {
  const int end = n.nx - n.nx % 8;
  const __m256 half = _mm256_set1_ps(0.5f);
  for (int i = 0; i < end; i += 8) {
    const std::size_t idx = row + std::size_t(i);
    const __m256 xb = _mm256_loadu_ps(ru + idx), yb = _mm256_loadu_ps(rv + idx), zb = _mm256_loadu_ps(rw + idx);
    const AxisV bx = axisV(xb, float(n.nx - 1), n.nx - 2), by = axisV(yb, float(n.ny - 1), n.ny - 2),
                bz = axisV(zb, float(n.nz - 1), n.nz - 2);
    const PairIndex ib = pairIndex(baseV(bx, by, bz, n.sy, n.sz));
    __m256 xf, yf, zf;
    traceNodesV(n, hs, ss, i, j, k, idx, xf, yf, zf);
    const AxisV fx = axisV(xf, float(n.nx - 1), n.nx - 2), fy = axisV(yf, float(n.ny - 1), n.ny - 2),
                fz = axisV(zf, float(n.nz - 1), n.nz - 2);
    const PairIndex iF = pairIndex(baseV(fx, fy, fz, n.sy, n.sz));
    const float* src[3] = {n.pu, n.pv, n.pw};
    const float* hp[3] = {hat.pu, hat.pv, hat.pw};
    float* dst[3] = {ru, rv, rw};
    for (int c = 0; c < 3; ++c) {
      __m256 lo, hi;
      minMax8V(src[c], ib, n.sy, n.sz, lo, hi);
      const __m256 back = lerp3At(hp[c], iF, fx.f, fy.f, fz.f, n.sy, n.sz);
      const __m256 corrected = _mm256_add_ps(_mm256_loadu_ps(hp[c] + idx),
                                             _mm256_mul_ps(half, _mm256_sub_ps(_mm256_loadu_ps(src[c] + idx), back)));
      _mm256_storeu_ps(dst[c] + idx, _mm256_min_ps(_mm256_max_ps(corrected, lo), hi));
    }
  }
  return end;
}
#undef MB_GATHER
#undef MB_LERP
#endif

/// Whether the AVX2 row kernels can run on grid g with these face arrays: a CPU with AVX2, 2+ cells per
/// axis and 32-bit indices.
bool avx2Usable(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w) {
#ifdef MB_ADVECTION_AVX2
  static const bool kCpuHasAvx2 = __builtin_cpu_supports("avx2");
  constexpr std::size_t kMax32 = std::size_t(std::numeric_limits<int>::max());
  return kCpuHasAvx2 && g.nx >= 2 && g.ny >= 2 && g.nz >= 2 && u.size() < kMax32 && v.size() < kMax32 &&
         w.size() < kMax32;
#else
  (void)g; (void)u; (void)v; (void)w;
  return false;
#endif
}

/// The cell-centred advection of every field of fs (the engine of advectScalar and advectCellScalars).
/// With dep set, MacCormack's backtraces are stored by the first pass and read by the second.
void advectCells(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                 AdvectionScheme scheme, const FieldSet& fs, const DepartureRows& depIn) {
  const float dtdx = float(dt / g.dx);
  const MacTracer back(u, v, w, -dtdx);
  const MacTracer fwd(u, v, w, dtdx);
  const DomainBox box{float(g.nx), float(g.ny), float(g.nz)};
  const int nx = g.nx, ny = g.ny, nz = g.nz;
  const std::size_t qy = std::size_t(nx), qz = std::size_t(nx) * std::size_t(ny);
  const bool mc = scheme == AdvectionScheme::MacCormack;
  const DepartureRows dep = mc ? depIn : DepartureRows{};
  const bool useAvx2 = avx2Usable(g, u, v, w);
  (void)useAvx2;

  // Semi-Lagrangian pass: hat(X) = q(X - dt u) with an RK2 backtrace, one trace for all fields.
  parallelBlocks(std::size_t(nz), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < ny; ++j) {
        const std::size_t row = qy * std::size_t(j) + qz * std::size_t(k);
        int i = 0;
#ifdef MB_ADVECTION_AVX2
        if (useAvx2) i = slRowAvx2(back, fs, int(qy), int(qz), box, j, k, row, dep);
#endif
        for (; i < nx; ++i) {
          const std::size_t idx = row + std::size_t(i);
          float x, y, z;
          back.traceFromCell(i, j, k, x, y, z);
          if (dep.x) { dep.x[idx] = x; dep.y[idx] = y; dep.z[idx] = z; }
          if (box.outside(x, y, z)) {
            for (int f = 0; f < fs.n; ++f) fs.hat[f][idx] = fs.outside[f];
            continue;
          }
          const Axis ax = axisAt(x - 0.5f, nx), ay = axisAt(y - 0.5f, ny), az = axisAt(z - 0.5f, nz);
          for (int f = 0; f < fs.n; ++f) fs.hat[f][idx] = lerp3(fs.q[f], ax, ay, az, qy, qz);
        }
      }
  });
  if (!mc) return;

  // MacCormack (Selle et al. 2008, eq. 5-7): out = hat + (q - A^R(hat))/2, limited; one forward trace
  // for all fields.
  parallelBlocks(std::size_t(nz), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < ny; ++j) {
        const std::size_t row = qy * std::size_t(j) + qz * std::size_t(k);
        int i = 0;
#ifdef MB_ADVECTION_AVX2
        if (useAvx2) i = macCormackRowAvx2(back, fwd, fs, int(qy), int(qz), box, j, k, row, dep);
#endif
        for (; i < nx; ++i) {
          const std::size_t idx = row + std::size_t(i);
          float xb, yb, zb;
          if (dep.x) { xb = dep.x[idx]; yb = dep.y[idx]; zb = dep.z[idx]; }
          else back.traceFromCell(i, j, k, xb, yb, zb);
          if (box.outside(xb, yb, zb)) {
            for (int f = 0; f < fs.n; ++f) fs.out[f][idx] = fs.outside[f];
            continue;
          }
          // The limiter bounds: the 8 values the forward semi-Lagrangian sample interpolated.
          const Trilinear tb = stencilOf(axisAt(xb - 0.5f, nx), axisAt(yb - 0.5f, ny), axisAt(zb - 0.5f, nz), qy, qz);
          float xf, yf, zf;
          fwd.traceFromCell(i, j, k, xf, yf, zf);
          if (box.outside(xf, yf, zf)) {
            for (int f = 0; f < fs.n; ++f) fs.out[f][idx] = fs.hat[f][idx];
            continue;
          }
          const Axis fx = axisAt(xf - 0.5f, nx), fy = axisAt(yf - 0.5f, ny), fz = axisAt(zf - 0.5f, nz);
          for (int f = 0; f < fs.n; ++f) {
            float lo, hi;
            applyTrilinearMinMax(fs.q[f], tb, lo, hi);
            const float qback = lerp3(fs.hat[f], fx, fy, fz, qy, qz);
            const float corrected = fs.hat[f][idx] + 0.5f * (fs.q[f][idx] - qback);
            // Clamp rather than revert: keeps second order where the bounds are not active.
            fs.out[f][idx] = std::clamp(corrected, lo, hi);
          }
        }
      }
  });
}

}  // namespace

Vec3f traceMac(const Array3f& u, const Array3f& v, const Array3f& w, float dtOverDx, const Vec3f& X) {
  const MacTracer t(u, v, w, dtOverDx);
  float x = X.x(), y = X.y(), z = X.z();
  t.trace(x, y, z);
  return Vec3f(x, y, z);
}

void advectField(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                 AdvectionScheme scheme, SampleOffset off, const Array3f& q, Array3f& out,
                 Array3f& scratch, float outsideValue) {
  if (!out.sameShape(q)) out.resize(q.nx, q.ny, q.nz);
  const bool mc = scheme == AdvectionScheme::MacCormack;
  if (mc && !scratch.sameShape(q)) scratch.resize(q.nx, q.ny, q.nz);
  // Cell-centred arrays (the common case) take the path whose first RK2 stage reads the faces directly.
  if (off.x == 0.5f && off.y == 0.5f && off.z == 0.5f && q.nx == g.nx && q.ny == g.ny && q.nz == g.nz) {
    FieldSet fs;
    fs.n = 1;
    fs.q[0] = q.ptr();
    fs.hat[0] = mc ? scratch.ptr() : out.ptr();
    fs.out[0] = out.ptr();
    fs.outside[0] = outsideValue;
    advectCells(g, u, v, w, dt, scheme, fs, DepartureRows{});
    return;
  }

  const float dtdx = float(dt / g.dx);
  const MacTracer back(u, v, w, -dtdx);
  const DomainBox box{float(g.nx), float(g.ny), float(g.nz)};
  const SampleLayout lq = SampleLayout::of(q, off.x, off.y, off.z);
  const int nx = q.nx, ny = q.ny, nz = q.nz;
  const float* pq = q.ptr();

  // Semi-Lagrangian pass: dst(X) = q(X - dt u) with an RK2 backtrace.
  auto slPass = [&](Array3f& dst) {
    float* pd = dst.ptr();
    parallelBlocks(std::size_t(nz), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
      for (int k = int(k0); k < int(k1); ++k)
        for (int j = 0; j < ny; ++j) {
          std::size_t idx = q.index(0, j, k);
          for (int i = 0; i < nx; ++i, ++idx) {
            float x = float(i) + off.x, y = float(j) + off.y, z = float(k) + off.z;
            back.trace(x, y, z);
            pd[idx] = box.outside(x, y, z) ? outsideValue : applyTrilinear(pq, trilinearAt(lq, x, y, z));
          }
        }
    });
  };

  if (!mc) {
    slPass(out);
    return;
  }

  // MacCormack (Selle et al. 2008, eq. 5-7): qhat = A(q); out = qhat + (q - A^R(qhat))/2, limited.
  slPass(scratch);
  const MacTracer fwd(u, v, w, dtdx);
  const float* ph = scratch.ptr();
  float* po = out.ptr();
  parallelBlocks(std::size_t(nz), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < ny; ++j) {
        std::size_t idx = q.index(0, j, k);
        for (int i = 0; i < nx; ++i, ++idx) {
          const float x0 = float(i) + off.x, y0 = float(j) + off.y, z0 = float(k) + off.z;
          float xb = x0, yb = y0, zb = z0;
          back.trace(xb, yb, zb);
          if (box.outside(xb, yb, zb)) { po[idx] = outsideValue; continue; }
          // The limiter bounds: the 8 values the forward semi-Lagrangian sample interpolated.
          float lo, hi;
          applyTrilinearMinMax(pq, trilinearAt(lq, xb, yb, zb), lo, hi);
          float xf = x0, yf = y0, zf = z0;
          fwd.trace(xf, yf, zf);
          const float qhat = ph[idx];
          if (box.outside(xf, yf, zf)) { po[idx] = qhat; continue; }
          const float qback = applyTrilinear(ph, trilinearAt(lq, xf, yf, zf));
          const float corrected = qhat + 0.5f * (pq[idx] - qback);
          // Clamp rather than revert: keeps second order where the bounds are not active.
          po[idx] = std::clamp(corrected, lo, hi);
        }
      }
  });
}

void advectScalar(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                  AdvectionScheme scheme, const Array3f& q, Array3f& out, Array3f& scratch, float outsideValue) {
  advectField(g, u, v, w, dt, scheme, SampleOffset{}, q, out, scratch, outsideValue);
}

void advectCellScalars(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                       AdvectionScheme scheme, std::span<const CellScalarField> fields, DeparturePoints& departure) {
  const bool mc = scheme == AdvectionScheme::MacCormack;
  for (std::size_t b = 0; b < fields.size(); b += kMaxFields) {
    FieldSet fs;
    fs.n = int(std::min<std::size_t>(kMaxFields, fields.size() - b));
    for (int f = 0; f < fs.n; ++f) {
      const CellScalarField& c = fields[b + std::size_t(f)];
      if (c.q->nx != g.nx || c.q->ny != g.ny || c.q->nz != g.nz)
        throw std::invalid_argument("advectCellScalars: a field is not cell-centred on the grid");
      if (!c.out->sameShape(*c.q)) c.out->resize(g.nx, g.ny, g.nz);
      if (mc && !c.scratch->sameShape(*c.q)) c.scratch->resize(g.nx, g.ny, g.nz);
      fs.q[f] = c.q->ptr();
      fs.hat[f] = mc ? c.scratch->ptr() : c.out->ptr();
      fs.out[f] = c.out->ptr();
      fs.outside[f] = c.outsideValue;
    }
    DepartureRows dep;
    if (mc) {
      for (Array3f* a : {&departure.x, &departure.y, &departure.z})
        if (a->nx != g.nx || a->ny != g.ny || a->nz != g.nz) a->resize(g.nx, g.ny, g.nz);
      dep = DepartureRows{departure.x.ptr(), departure.y.ptr(), departure.z.ptr()};
    }
    advectCells(g, u, v, w, dt, scheme, fs, dep);
  }
}

void advectNodeVectorField(const GridShape& g, double dt, AdvectionScheme scheme, const Array3f& nu,
                           const Array3f& nv, const Array3f& nw, Array3f& ou, Array3f& ov, Array3f& ow,
                           Array3f& bu, Array3f& bv, Array3f& bw) {
  const int nx = nu.nx, ny = nu.ny, nz = nu.nz;
  if (!nv.sameShape(nu) || !nw.sameShape(nu)) throw std::invalid_argument("advectNodeVectorField: shapes differ");
  const bool mc = scheme == AdvectionScheme::MacCormack;
  for (Array3f* a : {&ou, &ov, &ow}) if (!a->sameShape(nu)) a->resize(nx, ny, nz);
  if (mc) for (Array3f* a : {&bu, &bv, &bw}) if (!a->sameShape(nu)) a->resize(nx, ny, nz);
  const float s = float(dt / g.dx);
  const SampleLayout l = SampleLayout::nodes(nu);
  const float *pu = nu.ptr(), *pv = nv.ptr(), *pw = nw.ptr();
  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * std::size_t(ny);
  bool useAvx2 = false;
#ifdef MB_ADVECTION_AVX2
  static const bool kCpuHasAvx2 = __builtin_cpu_supports("avx2");
  useAvx2 = kCpuHasAvx2 && nx >= 2 && ny >= 2 && nz >= 2 && nu.size() < std::size_t(std::numeric_limits<int>::max());
  const NodeField field{pu, pv, pw, nx, ny, nz, int(sy), int(sz)};
#endif
  (void)useAvx2;

  // RK2 midpoint trace over sgn * dt from node idx at (x, y, z), through the node velocity.
  auto trace = [&](std::size_t idx, float sgn, float& x, float& y, float& z) {
    const float h = 0.5f * sgn * s;
    const Trilinear t = trilinearAt(l, x + h * pu[idx], y + h * pv[idx], z + h * pw[idx]);
    x += sgn * s * applyTrilinear(pu, t);
    y += sgn * s * applyTrilinear(pv, t);
    z += sgn * s * applyTrilinear(pw, t);
  };
  const float hb = 0.5f * -1.f * s, sb = -1.f * s, hf = 0.5f * 1.f * s, sf = 1.f * s;

  // Semi-Lagrangian pass; MacCormack keeps the departure points in b* for its second pass (each node reads
  // back only its own, before it overwrites it with its result).
  float *qu = ou.ptr(), *qv = ov.ptr(), *qw = ow.ptr();
  float *du = mc ? bu.ptr() : nullptr, *dv = mc ? bv.ptr() : nullptr, *dw = mc ? bw.ptr() : nullptr;
  parallelBlocks(std::size_t(nz), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < ny; ++j) {
        const std::size_t row = sy * std::size_t(j) + sz * std::size_t(k);
        int i = 0;
#ifdef MB_ADVECTION_AVX2
        if (useAvx2) i = nodeSlRowAvx2(field, hb, sb, j, k, row, qu, qv, qw, du, dv, dw);
#endif
        for (; i < nx; ++i) {
          const std::size_t idx = row + std::size_t(i);
          float x = float(i), y = float(j), z = float(k);
          trace(idx, -1.f, x, y, z);
          if (du) { du[idx] = x; dv[idx] = y; dw[idx] = z; }
          const Trilinear t = trilinearAt(l, x, y, z);
          qu[idx] = applyTrilinear(pu, t); qv[idx] = applyTrilinear(pv, t); qw[idx] = applyTrilinear(pw, t);
        }
      }
  });
  (void)hb; (void)sb; (void)hf; (void)sf;
  if (!mc) return;

  // MacCormack with the Selle et al. 2008 limiter, per component.
#ifdef MB_ADVECTION_AVX2
  const NodeField hatField{qu, qv, qw, nx, ny, nz, int(sy), int(sz)};
#endif
  parallelBlocks(std::size_t(nz), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < ny; ++j) {
        const std::size_t row = sy * std::size_t(j) + sz * std::size_t(k);
        int i = 0;
#ifdef MB_ADVECTION_AVX2
        if (useAvx2) i = nodeMacCormackRowAvx2(field, hatField, hf, sf, j, k, row, du, dv, dw);
#endif
        for (; i < nx; ++i) {
          const std::size_t idx = row + std::size_t(i);
          const Trilinear tb = trilinearAt(l, du[idx], dv[idx], dw[idx]);
          float lu, hu, lv, hv, lw, hw;
          applyTrilinearMinMax(pu, tb, lu, hu);
          applyTrilinearMinMax(pv, tb, lv, hv);
          applyTrilinearMinMax(pw, tb, lw, hw);
          float xf = float(i), yf = float(j), zf = float(k);
          trace(idx, 1.f, xf, yf, zf);
          const Trilinear tf = trilinearAt(l, xf, yf, zf);
          const float cu = applyTrilinear(qu, tf), cv = applyTrilinear(qv, tf), cw = applyTrilinear(qw, tf);
          du[idx] = std::clamp(qu[idx] + 0.5f * (pu[idx] - cu), lu, hu);
          dv[idx] = std::clamp(qv[idx] + 0.5f * (pv[idx] - cv), lv, hv);
          dw[idx] = std::clamp(qw[idx] + 0.5f * (pw[idx] - cw), lw, hw);
        }
      }
  });
  std::swap(ou, bu);
  std::swap(ov, bv);
  std::swap(ow, bw);
}

namespace {

// Is the face between cell c and its neighbour c + e_axis closed? (both in the grid)
inline bool closedBetween(const GridShape& g, const FaceWeights& f, int axis, int i, int j, int k) {
  switch (axis) {
    case 0: return f.x(i + 1, j, k) == 0.0f;
    case 1: return f.y(i, j + 1, k) == 0.0f;
    default: return f.z(i, j, k + 1) == 0.0f;
  }
  (void)g;
}

// Walks from cell a to cell b one axis after the other in `order`, one face at a time; false if a closed
// face is in the way.
bool reaches(const GridShape& g, const FaceWeights& f, const int a[3], const int b[3], const int order[3]) {
  int c[3] = {a[0], a[1], a[2]};
  for (int o = 0; o < 3; ++o) {
    const int axis = order[o];
    while (c[axis] != b[axis]) {
      const int step = b[axis] > c[axis] ? 1 : -1;
      int lo[3] = {c[0], c[1], c[2]};
      if (step < 0) lo[axis] -= 1;
      if (closedBetween(g, f, axis, lo[0], lo[1], lo[2])) return false;
      c[axis] += step;
    }
  }
  return true;
}

bool reachesAnyOrder(const GridShape& g, const FaceWeights& f, const int a[3], const int b[3]) {
  static constexpr int orders[3][3] = {{0, 1, 2}, {1, 2, 0}, {2, 0, 1}};
  for (const auto& o : orders)
    if (reaches(g, f, a, b, o)) return true;
  return false;
}

}  // namespace

void cellsNearClosedFaces(const GridShape& g, const FaceWeights& closed, int reach, std::vector<std::uint32_t>& cells,
                          std::vector<std::uint8_t>& mask, std::vector<std::uint8_t>& scratch) {
  const int nx = g.nx, ny = g.ny, nz = g.nz;
  const std::size_t n = g.cellCount(), sy = std::size_t(nx), sz = std::size_t(nx) * std::size_t(ny);
  const std::size_t rows = std::size_t(ny) * std::size_t(nz);
  if (mask.size() != n) mask.assign(n, 0);
  const float* fx = closed.x.ptr();
  const float* fy = closed.y.ptr();
  const float* fz = closed.z.ptr();
  // The cells with a closed face (domain-side faces included): the box of a face (its two cells grown by
  // reach) is the union of the boxes of these cells, so growing them by reach gives the same set.
  std::uint8_t* a = mask.data();
  parallelBlocks(rows, 64, [&](std::size_t r0, std::size_t r1) {
    for (std::size_t row = r0; row < r1; ++row) {
      const std::size_t j = row % std::size_t(ny), k = row / std::size_t(ny);
      const float* x = fx + row * (sy + 1);
      const float* y = fy + sy * (j + std::size_t(ny + 1) * k);
      const float* z = fz + row * sy;
      std::uint8_t* out = a + row * sy;
      for (int i = 0; i < nx; ++i)
        out[i] = std::uint8_t((x[i] == 0.0f) | (x[i + 1] == 0.0f) | (y[i] == 0.0f) | (y[sy + std::size_t(i)] == 0.0f) |
                              (z[i] == 0.0f) | (z[sz + std::size_t(i)] == 0.0f));
    }
  });
  dilateMaskBox(mask, scratch, nx, ny, nz, reach);
  cells.clear();
  const std::uint8_t* m = mask.data();
  for (std::size_t c = 0; c < n; ++c)
    if (m[c]) cells.push_back(std::uint32_t(c));
}

int visibilityReach(const Array3f& u, const Array3f& v, const Array3f& w, double dt, double dx) {
  const double speed = std::max({maxAbs(u.data), maxAbs(v.data), maxAbs(w.data)});
  return int(std::ceil(speed * dt / dx)) + 2;
}

void advectCellScalarsVisible(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                              const FaceWeights& closed, const std::vector<std::uint32_t>& cells,
                              std::span<const CellScalarField> fields) {
  const float dtdx = float(dt / g.dx);
  const int n[3] = {g.nx, g.ny, g.nz};
  parallelBlocks(cells.size(), 1024, [&](std::size_t b0, std::size_t b1) {
    for (std::size_t e = b0; e < b1; ++e) {
      const std::size_t idx = cells[e];
      const int d[3] = {int(idx % std::size_t(g.nx)), int((idx / std::size_t(g.nx)) % std::size_t(g.ny)),
                        int(idx / (std::size_t(g.nx) * std::size_t(g.ny)))};
      const Vec3f X = traceMac(u, v, w, -dtdx, Vec3f(d[0] + 0.5f, d[1] + 0.5f, d[2] + 0.5f));
      bool outside = false;
      int s[3];
      for (int a = 0; a < 3; ++a) {
        outside = outside || X[a] < 0.0f || X[a] > float(n[a]);
        s[a] = std::clamp(int(std::floor(X[a])), 0, n[a] - 1);
      }
      if (outside) continue;  // inflow through an open side: the advection's value stands
      if (!reachesAnyOrder(g, closed, d, s)) {
        for (const CellScalarField& f : fields) f.out->data[idx] = f.q->data[idx];
        continue;
      }
      // The trilinear stencil at X, cells reachable from s within the block.
      int base[3];
      float t[3];
      for (int a = 0; a < 3; ++a) {
        const float c = std::clamp(X[a] - 0.5f, 0.0f, float(n[a] - 1));
        base[a] = std::min(int(std::floor(c)), std::max(n[a] - 2, 0));
        t[a] = n[a] > 1 ? c - float(base[a]) : 0.0f;
      }
      float wsum = 0.0f;
      float wc[8];
      std::size_t ic[8];
      for (int q = 0; q < 8; ++q) {
        const int c[3] = {std::min(base[0] + (q & 1), n[0] - 1), std::min(base[1] + ((q >> 1) & 1), n[1] - 1),
                          std::min(base[2] + ((q >> 2) & 1), n[2] - 1)};
        float wq = ((q & 1) ? t[0] : 1.0f - t[0]) * (((q >> 1) & 1) ? t[1] : 1.0f - t[1]) * (((q >> 2) & 1) ? t[2] : 1.0f - t[2]);
        if (!reachesAnyOrder(g, closed, s, c)) wq = 0.0f;
        wc[q] = wq;
        ic[q] = std::size_t(c[0]) + std::size_t(g.nx) * (std::size_t(c[1]) + std::size_t(g.ny) * std::size_t(c[2]));
        wsum += wq;
      }
      const std::size_t sIdx = std::size_t(s[0]) + std::size_t(g.nx) * (std::size_t(s[1]) + std::size_t(g.ny) * std::size_t(s[2]));
      for (const CellScalarField& f : fields) {
        if (!(wsum > 0.0f)) { f.out->data[idx] = f.q->data[sIdx]; continue; }
        float acc = 0.0f;
        for (int q = 0; q < 8; ++q) acc += wc[q] * f.q->data[ic[q]];
        f.out->data[idx] = acc / wsum;
      }
    }
  });
}

}  // namespace mb
