#include "engine/fluid/velocity.h"

#include <algorithm>
#include <cmath>
#include <tuple>
#include <utility>

#include "engine/core/parallel.h"
#include "engine/grid/interpolate.h"

namespace mb {

namespace {

constexpr std::size_t kSlabGrain = 1;
/// Below this fraction of |omega|/dx, grad|omega| is treated as unresolved (see the header).
constexpr double kConfinementGradFloor = 1e-2;

void ensure(Array3f& a, int x, int y, int z) {
  if (a.nx != x || a.ny != y || a.nz != z) a.resize(x, y, z);
}

/// Derivative (per unit index) of a node array along one axis at position i of n, with index step s:
/// central inside, one-sided on the boundary, 0 on a 1-wide axis.
inline float nodeDiff(const float* p, std::size_t idx, int i, int n, std::size_t s) {
  if (n <= 1) return 0.f;
  if (i == 0) return p[idx + s] - p[idx];
  if (i == n - 1) return p[idx] - p[idx - s];
  return 0.5f * (p[idx + s] - p[idx - s]);
}

}  // namespace

void NodeVelocityWorkspace::resize(const GridShape& g, bool macCormack, bool vorticity) {
  const int x = g.nx + 1, y = g.ny + 1, z = g.nz + 1;
  for (Array3f* a : {&nu, &nv, &nw, &au, &av, &aw}) ensure(*a, x, y, z);
  if (macCormack) for (Array3f* a : {&bu, &bv, &bw}) ensure(*a, x, y, z);
  if (vorticity) ensure(omega, x, y, z);
  ensure(ru, g.nx + 1, g.ny, g.nz);
  ensure(su, g.nx + 1, g.ny, g.nz);
  ensure(rv, g.nx, g.ny + 1, g.nz);
  ensure(sv, g.nx, g.ny + 1, g.nz);
  ensure(rw, g.nx, g.ny, g.nz + 1);
  ensure(sw, g.nx, g.ny, g.nz + 1);
}

void averageFacesToNodes(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w,
                         Array3f& nu, Array3f& nv, Array3f& nw) {
  const int nx = g.nx, ny = g.ny, nz = g.nz;
  ensure(nu, nx + 1, ny + 1, nz + 1);
  ensure(nv, nx + 1, ny + 1, nz + 1);
  ensure(nw, nx + 1, ny + 1, nz + 1);
  // Mean of the (up to) 2x2 faces around a node in the two tangential axes a (index ia in [0,na)) and b.
  // Pairwise sums keep a uniform field exactly uniform.
  auto mean4 = [](const Array3f& f, int i, int j, int k, int a0, int a1, int b0, int b1, int axisA, int axisB) {
    auto val = [&](int da, int db) {
      int ii = i, jj = j, kk = k;
      (axisA == 0 ? ii : axisA == 1 ? jj : kk) = da;
      (axisB == 0 ? ii : axisB == 1 ? jj : kk) = db;
      return f(ii, jj, kk);
    };
    if (a0 == a1 && b0 == b1) return val(a0, b0);
    if (a0 == a1) return 0.5f * (val(a0, b0) + val(a0, b1));
    if (b0 == b1) return 0.5f * (val(a0, b0) + val(a1, b0));
    return 0.25f * ((val(a0, b0) + val(a1, b0)) + (val(a0, b1) + val(a1, b1)));
  };
  auto range = [](int c, int n, int& lo, int& hi) {
    lo = std::max(c - 1, 0);
    hi = std::min(c, n - 1);
  };
  parallelBlocks(std::size_t(nz + 1), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k) {
      int kl, kh;
      range(k, nz, kl, kh);
      for (int j = 0; j <= ny; ++j) {
        int jl, jh;
        range(j, ny, jl, jh);
        auto generic = [&](int i) {
          int il, ih;
          range(i, nx, il, ih);
          nu(i, j, k) = mean4(u, i, j, k, jl, jh, kl, kh, 1, 2);
          nv(i, j, k) = mean4(v, i, j, k, il, ih, kl, kh, 0, 2);
          nw(i, j, k) = mean4(w, i, j, k, il, ih, jl, jh, 0, 1);
        };
        if (j == 0 || j == ny || k == 0 || k == nz || nx < 2) {
          for (int i = 0; i <= nx; ++i) generic(i);
          continue;
        }
        // Interior row: all four faces exist for i in [1, nx-1]; the same pairwise sums as mean4.
        generic(0);
        generic(nx);
        const float* u00 = &u(0, j - 1, k - 1);
        const float* u10 = &u(0, j, k - 1);
        const float* u01 = &u(0, j - 1, k);
        const float* u11 = &u(0, j, k);
        const float* v0 = &v(0, j, k - 1);
        const float* v1 = &v(0, j, k);
        const float* w0 = &w(0, j - 1, k);
        const float* w1 = &w(0, j, k);
        float* ou = &nu(0, j, k);
        float* ov = &nv(0, j, k);
        float* ow = &nw(0, j, k);
        for (int i = 1; i < nx; ++i) {
          ou[i] = 0.25f * ((u00[i] + u10[i]) + (u01[i] + u11[i]));
          ov[i] = 0.25f * ((v0[i - 1] + v0[i]) + (v1[i - 1] + v1[i]));
          ow[i] = 0.25f * ((w0[i - 1] + w0[i]) + (w1[i - 1] + w1[i]));
        }
      }
    }
  });
}

void addNodeDeltaToFaces(const GridShape& g, const DomainBoundary& bc, const Array3f& du, const Array3f& dv,
                         const Array3f& dw, Array3f& u, Array3f& v, Array3f& w, float scale) {
  const int nx = g.nx, ny = g.ny, nz = g.nz;
  const bool wallX0 = bc[int(Side::XMin)] == BoundaryKind::Wall, wallX1 = bc[int(Side::XMax)] == BoundaryKind::Wall;
  const bool wallY0 = bc[int(Side::YMin)] == BoundaryKind::Wall, wallY1 = bc[int(Side::YMax)] == BoundaryKind::Wall;
  const bool wallZ0 = bc[int(Side::ZMin)] == BoundaryKind::Wall, wallZ1 = bc[int(Side::ZMax)] == BoundaryKind::Wall;
  // Node strides (node arrays are (nx+1, ny+1, nz+1)).
  const std::size_t sy = std::size_t(nx + 1), sz = std::size_t(nx + 1) * std::size_t(ny + 1);
  const float* pu = du.ptr();
  const float* pv = dv.ptr();
  const float* pw = dw.ptr();
  const float q4 = 0.25f * scale;
  auto quad = [q4](const float* p, std::size_t n0, std::size_t a, std::size_t b) {
    return q4 * ((p[n0] + p[n0 + a]) + (p[n0 + b] + p[n0 + a + b]));
  };
  parallelBlocks(std::size_t(nz + 1), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j <= ny; ++j) {
        const std::size_t n0 = sy * std::size_t(j) + sz * std::size_t(k);  // node (0, j, k)
        // x-faces (i, j, k): nodes (i, j..j+1, k..k+1).
        if (j < ny && k < nz) {
          float* f = &u(0, j, k);
          const int lo = wallX0 ? 1 : 0, hi = wallX1 ? nx - 1 : nx;
          for (int i = lo; i <= hi; ++i) f[i] += quad(pu, n0 + std::size_t(i), sy, sz);
        }
        // y-faces (i, j, k): nodes (i..i+1, j, k..k+1).
        if (k < nz && !((j == 0 && wallY0) || (j == ny && wallY1))) {
          float* f = &v(0, j, k);
          for (int i = 0; i < nx; ++i) f[i] += quad(pv, n0 + std::size_t(i), 1, sz);
        }
        // z-faces (i, j, k): nodes (i..i+1, j..j+1, k).
        if (j < ny && !((k == 0 && wallZ0) || (k == nz && wallZ1))) {
          float* f = &w(0, j, k);
          for (int i = 0; i < nx; ++i) f[i] += quad(pw, n0 + std::size_t(i), 1, sy);
        }
      }
  });
}

void zeroOwnedFaces(const GridShape& g, const DomainBoundary& bc, const Array3u8* kind, const FaceWeights* closed,
                    Array3f& fu, Array3f& fv, Array3f& fw) {
  const std::uint8_t solid = std::uint8_t(CellKind::Solid);
  const bool hasKind = kind && kind->size() == g.cellCount();
  const bool hasClosed = closed && !closed->empty();
  Array3f* faces[3] = {&fu, &fv, &fw};
  const Array3f* weights[3] = {hasClosed ? &closed->x : nullptr, hasClosed ? &closed->y : nullptr,
                               hasClosed ? &closed->z : nullptr};
  const int n[3] = {g.nx, g.ny, g.nz};
  const std::size_t cy = std::size_t(g.nx), cz = std::size_t(g.nx) * std::size_t(g.ny);
  for (int axis = 0; axis < 3; ++axis) {
    Array3f& F = *faces[axis];
    const Array3f* W = weights[axis];
    const bool wall0 = bc[2 * axis] == BoundaryKind::Wall, wall1 = bc[2 * axis + 1] == BoundaryKind::Wall;
    parallelBlocks(std::size_t(F.nz), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
      for (int k = int(k0); k < int(k1); ++k)
        for (int j = 0; j < F.ny; ++j) {
          float* row = &F(0, j, k);
          const int c = axis == 1 ? j : k;  // the row's face index along y or z
          if (axis != 0 && ((c == 0 && wall0) || (c == n[axis] && wall1))) {
            std::fill(row, row + F.nx, 0.f);
            continue;
          }
          if (axis == 0) {
            if (wall0) row[0] = 0.f;
            if (wall1) row[g.nx] = 0.f;
          }
          if (W) {
            const float* wr = &(*W)(0, j, k);
            for (int i = 0; i < F.nx; ++i)
              if (wr[i] == 0.f) row[i] = 0.f;
          }
          if (!hasKind) continue;
          // Face (i, j, k) of this axis lies between cell (i, j, k) and the cell one step down the axis.
          const std::uint8_t* kc = kind->ptr();
          if (axis == 0) {
            const std::uint8_t* kr = kc + cy * std::size_t(j) + cz * std::size_t(k);
            for (int i = 0; i < F.nx; ++i)
              if ((i > 0 && kr[i - 1] == solid) || (i < g.nx && kr[i] == solid)) row[i] = 0.f;
          } else {
            // The cells above (index c) and below (c - 1) along the axis, in the row's other indices.
            const std::size_t here = cy * std::size_t(j) + cz * std::size_t(k), step = axis == 1 ? cy : cz;
            const std::uint8_t* up = c < n[axis] ? kc + here : nullptr;
            const std::uint8_t* dn = c > 0 ? kc + here - step : nullptr;
            for (int i = 0; i < F.nx; ++i)
              if ((up && up[i] == solid) || (dn && dn[i] == solid)) row[i] = 0.f;
          }
        }
    });
  }
}

/// One component's residual r advected semi-Lagrangian over dt: each face of axis A traces back along the
/// MAC velocity at the face (its own component, the 4-face means of the other two) with one Euler step
/// and samples r trilinearly there; a departure point outside the domain takes 0. One trace per face
/// instead of advectField's RK2 midpoint (two full MAC samples): the residual is a grid-scale correction,
/// and a uniform flow still carries it exactly. Rows of faces with their neighbours' rows as pointers.
template <int A>
void advectFaceComponent(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                         const Array3f& r, Array3f& out) {
  if (!out.sameShape(r)) out.resize(r.nx, r.ny, r.nz);
  if (r.nx < 2 || r.ny < 2 || r.nz < 2) {  // a grid one cell thick: the residual stays in place, as before
    out = r;
    return;
  }
  const float c = float(dt / g.dx);
  const float ox = A == 0 ? 0.f : 0.5f, oy = A == 1 ? 0.f : 0.5f, oz = A == 2 ? 0.f : 0.5f;
  const float bx = float(g.nx), by = float(g.ny), bz = float(g.nz);
  const float hx = float(r.nx - 1), hy = float(r.ny - 1), hz = float(r.nz - 1);
  const std::size_t sy = std::size_t(r.nx), sz = std::size_t(r.nx) * std::size_t(r.ny);
  const int nx = g.nx, ny = g.ny, nz = g.nz;
  const float* pr = r.ptr();
  float* po = out.ptr();
  parallelBlocks(std::size_t(r.nz), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < r.ny; ++j) {
        float* orow = po + r.index(0, j, k);
        const float y0 = float(j) + oy, z0 = float(k) + oz;
        // trilinearAt's clamped stencil written out (every axis of r has 2 or more samples here).
        auto sample = [&](int i, float a, float b, float d) {
          const float x = float(i) + ox - c * a, y = y0 - c * b, z = z0 - c * d;
          if (x < 0 || y < 0 || z < 0 || x > bx || y > by || z > bz) { orow[i] = 0.f; return; }
          const float gx = std::clamp(x - ox, 0.f, hx), gy = std::clamp(y - oy, 0.f, hy), gz = std::clamp(z - oz, 0.f, hz);
          const int i0 = std::min(int(gx), r.nx - 2), j0 = std::min(int(gy), r.ny - 2), k0 = std::min(int(gz), r.nz - 2);
          const float fx = gx - float(i0), fy = gy - float(j0), fz = gz - float(k0);
          const float* q = pr + std::size_t(i0) + sy * std::size_t(j0) + sz * std::size_t(k0);
          const float c00 = q[0] + fx * (q[1] - q[0]);
          const float c10 = q[sy] + fx * (q[sy + 1] - q[sy]);
          const float c01 = q[sz] + fx * (q[sz + 1] - q[sz]);
          const float c11 = q[sz + sy] + fx * (q[sz + sy + 1] - q[sz + sy]);
          const float c0 = c00 + fy * (c10 - c00), c1 = c01 + fy * (c11 - c01);
          orow[i] = c0 + fz * (c1 - c0);
        };
        if constexpr (A == 0) {
          // x-face (i, j, k): v-faces (i-1..i, j..j+1, k), w-faces (i-1..i, j, k..k+1); i-1 and i clamped.
          const float* own = &u(0, j, k);
          const float *v0 = &v(0, j, k), *v1 = &v(0, j + 1, k), *w0 = &w(0, j, k), *w1 = &w(0, j, k + 1);
          for (int i = 0; i <= nx; ++i) {
            const int il = std::max(i - 1, 0), ih = std::min(i, nx - 1);
            sample(i, own[i], 0.25f * ((v0[il] + v0[ih]) + (v1[il] + v1[ih])),
                   0.25f * ((w0[il] + w0[ih]) + (w1[il] + w1[ih])));
          }
        } else if constexpr (A == 1) {
          // y-face (i, j, k): u-faces (i..i+1, j-1..j, k), w-faces (i, j-1..j, k..k+1); j-1 and j clamped.
          const int jl = std::max(j - 1, 0), jh = std::min(j, ny - 1);
          const float* own = &v(0, j, k);
          const float *ua = &u(0, jl, k), *ub = &u(0, jh, k);
          const float *wa0 = &w(0, jl, k), *wb0 = &w(0, jh, k), *wa1 = &w(0, jl, k + 1), *wb1 = &w(0, jh, k + 1);
          for (int i = 0; i < nx; ++i)
            sample(i, 0.25f * ((ua[i] + ua[i + 1]) + (ub[i] + ub[i + 1])), own[i],
                   0.25f * ((wa0[i] + wb0[i]) + (wa1[i] + wb1[i])));
        } else {
          // z-face (i, j, k): u-faces (i..i+1, j, k-1..k), v-faces (i, j..j+1, k-1..k); k-1 and k clamped.
          const int kl = std::max(k - 1, 0), kh = std::min(k, nz - 1);
          const float* own = &w(0, j, k);
          const float *ua = &u(0, j, kl), *ub = &u(0, j, kh);
          const float *va0 = &v(0, j, kl), *vb0 = &v(0, j, kh), *va1 = &v(0, j + 1, kl), *vb1 = &v(0, j + 1, kh);
          for (int i = 0; i < nx; ++i)
            sample(i, 0.25f * ((ua[i] + ua[i + 1]) + (ub[i] + ub[i + 1])),
                   0.25f * ((va0[i] + vb0[i]) + (va1[i] + vb1[i])), own[i]);
        }
      }
  });
}

void faceResidual(const GridShape& g, const DomainBoundary& bc, const Array3f& u, const Array3f& v,
                  const Array3f& w, const Array3f& nu, const Array3f& nv, const Array3f& nw, Array3f& ru,
                  Array3f& rv, Array3f& rw, const Array3u8* kind, const FaceWeights* closed) {
  ru = u;  // reuses the allocation once sized
  rv = v;
  rw = w;
  addNodeDeltaToFaces(g, bc, nu, nv, nw, ru, rv, rw, -1.f);
  zeroOwnedFaces(g, bc, kind, closed, ru, rv, rw);
}

void advectNodeVelocity(const GridShape& g, double dt, AdvectionScheme scheme, const Array3f& nu,
                        const Array3f& nv, const Array3f& nw, Array3f& ou, Array3f& ov, Array3f& ow,
                        Array3f& bu, Array3f& bv, Array3f& bw) {
  // The kernel (with its SIMD rows) lives with the other advection kernels.
  advectNodeVectorField(g, dt, scheme, nu, nv, nw, ou, ov, ow, bu, bv, bw);
}

void addBuoyancyAtNodes(const GridShape& g, double dt, const VelocityForces& f, Array3f& fu, Array3f& fv,
                        Array3f& fw) {
  const bool hasRho = f.density && f.buoyancyAlpha != 0;
  const bool hasT = f.temperature && f.buoyancyBeta != 0;
  if (!hasRho && !hasT && !f.applyGravity) return;
  const double gmag = f.gravity.norm();
  const Vec3d up = gmag > 0 ? Vec3d(-f.gravity / gmag) : Vec3d::Zero();
  const Vec3d gdt = f.applyGravity ? Vec3d(dt * f.gravity) : Vec3d::Zero();
  // The ambient as the float fields store it, so a field filled with the ambient gives exactly no force.
  const double Tamb = double(float(f.ambientTemperature));
  const int nx = g.nx, ny = g.ny, nz = g.nz;
  const std::size_t cy = std::size_t(nx), cz = std::size_t(nx) * std::size_t(ny);
  const float* pr = hasRho ? f.density->ptr() : nullptr;
  const float* pt = hasT ? f.temperature->ptr() : nullptr;
  auto sum8 = [](const float* p, std::size_t c0, std::size_t sy, std::size_t sz) {
    const float* a = p + c0;
    return ((double(a[0]) + a[1]) + (double(a[sy]) + a[sy + 1])) +
           ((double(a[sz]) + a[sz + 1]) + (double(a[sz + sy]) + a[sz + sy + 1]));
  };
  parallelBlocks(std::size_t(nz + 1), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k) {
      const int kl = std::max(k - 1, 0), kh = std::min(k, nz - 1);
      for (int j = 0; j <= ny; ++j) {
        const int jl = std::max(j - 1, 0), jh = std::min(j, ny - 1);
        if (j > 0 && j < ny && k > 0 && k < nz) {
          // Interior row: the 2x2x2 cells (i-1..i, j-1..j, k-1..k) by fixed offsets, the same operations as
          // the general loop below.
          const std::size_t r0 = cy * std::size_t(j - 1) + cz * std::size_t(k - 1);
          float* pu = &fu(0, j, k);
          float* pv = &fv(0, j, k);
          float* pw = &fw(0, j, k);
          for (int i = 1; i < nx; ++i) {
            const std::size_t c0 = std::size_t(i - 1) + r0;
            double s = 0;
            if (hasRho) s -= f.buoyancyAlpha * sum8(pr, c0, cy, cz) / 8;
            if (hasT) s += f.buoyancyBeta * (sum8(pt, c0, cy, cz) / 8 - Tamb);
            const double ds = dt * s;
            pu[i] += float(ds * up.x() + gdt.x());
            pv[i] += float(ds * up.y() + gdt.y());
            pw[i] += float(ds * up.z() + gdt.z());
          }
        }
        for (int i = 0; i <= nx; ++i) {
          if (i == 1 && j > 0 && j < ny && k > 0 && k < nz) i = nx;  // the interior is done
          const int il = std::max(i - 1, 0), ih = std::min(i, nx - 1);
          // Means of the up-to-8 cells around the node; accumulated in double.
          double rho = 0, T = 0;
          int n = 0;
          if (i > 0 && i < nx && j > 0 && j < ny && k > 0 && k < nz) {
            // Interior node: the 2x2x2 cells (i-1..i, j-1..j, k-1..k) by fixed offsets.
            const std::size_t c0 = std::size_t(i - 1) + cy * std::size_t(j - 1) + cz * std::size_t(k - 1);
            if (hasRho) rho = sum8(pr, c0, cy, cz);
            if (hasT) T = sum8(pt, c0, cy, cz);
            n = 8;
          } else {
            for (int c = kl; c <= kh; ++c)
              for (int b = jl; b <= jh; ++b)
                for (int a = il; a <= ih; ++a) {
                  const std::size_t q = std::size_t(a) + cy * std::size_t(b) + cz * std::size_t(c);
                  if (hasRho) rho += pr[q];
                  if (hasT) T += pt[q];
                  ++n;
                }
          }
          // FSJ 2001 eq. 8: f = (-alpha rho + beta (T - T_amb)) up.
          double s = 0;
          if (hasRho) s -= f.buoyancyAlpha * rho / n;
          if (hasT) s += f.buoyancyBeta * (T / n - Tamb);
          const Vec3d dv = dt * s * up + gdt;
          fu(i, j, k) += float(dv.x());
          fv(i, j, k) += float(dv.y());
          fw(i, j, k) += float(dv.z());
        }
      }
    }
  });
}

namespace {
/// Curl (per unit index) of the node velocity at node (i,j,k).
inline void nodeCurl(const float* pu, const float* pv, const float* pw, std::size_t idx, int i, int j, int k,
                     int nx, int ny, int nz, std::size_t sy, std::size_t sz, float& ox, float& oy, float& oz) {
  const float dwdy = nodeDiff(pw, idx, j, ny, sy), dvdz = nodeDiff(pv, idx, k, nz, sz);
  const float dudz = nodeDiff(pu, idx, k, nz, sz), dwdx = nodeDiff(pw, idx, i, nx, 1);
  const float dvdx = nodeDiff(pv, idx, i, nx, 1), dudy = nodeDiff(pu, idx, j, ny, sy);
  ox = dwdy - dvdz;
  oy = dudz - dwdx;
  oz = dvdx - dudy;
}
/// nodeCurl at a node whose six neighbours exist (central differences only, no boundary tests).
inline void nodeCurlInterior(const float* pu, const float* pv, const float* pw, std::size_t idx, std::size_t sy,
                             std::size_t sz, float& ox, float& oy, float& oz) {
  const float dwdy = 0.5f * (pw[idx + sy] - pw[idx - sy]), dvdz = 0.5f * (pv[idx + sz] - pv[idx - sz]);
  const float dudz = 0.5f * (pu[idx + sz] - pu[idx - sz]), dwdx = 0.5f * (pw[idx + 1] - pw[idx - 1]);
  const float dvdx = 0.5f * (pv[idx + 1] - pv[idx - 1]), dudy = 0.5f * (pu[idx + sy] - pu[idx - sy]);
  ox = dwdy - dvdz;
  oy = dudz - dwdx;
  oz = dvdx - dudy;
}
}  // namespace

void nodeVorticityMagnitude(const GridShape& g, const Array3f& nu, const Array3f& nv, const Array3f& nw,
                            Array3f& omegaMag) {
  const int nx = nu.nx, ny = nu.ny, nz = nu.nz;
  ensure(omegaMag, nx, ny, nz);
  const float inv = float(1.0 / g.dx);
  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * std::size_t(ny);
  const float *pu = nu.ptr(), *pv = nv.ptr(), *pw = nw.ptr();
  float* po = omegaMag.ptr();
  parallelBlocks(std::size_t(nz), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < ny; ++j) {
        const std::size_t row = nu.index(0, j, k);
        const bool inner = j > 0 && j < ny - 1 && k > 0 && k < nz - 1;
        for (int i = 0; i < nx; ++i) {
          const std::size_t idx = row + std::size_t(i);
          float ox, oy, oz;
          if (inner && i > 0 && i < nx - 1) nodeCurlInterior(pu, pv, pw, idx, sy, sz, ox, oy, oz);
          else nodeCurl(pu, pv, pw, idx, i, j, k, nx, ny, nz, sy, sz, ox, oy, oz);
          po[idx] = inv * std::sqrt(ox * ox + oy * oy + oz * oz);
        }
      }
  });
}

void addVorticityConfinementAtNodes(const GridShape& g, double dt, double epsilon, const Array3f& nu,
                                    const Array3f& nv, const Array3f& nw, const Array3f& omegaMag, Array3f& fu,
                                    Array3f& fv, Array3f& fw) {
  if (epsilon == 0) return;
  const int nx = nu.nx, ny = nu.ny, nz = nu.nz;
  const double invDx = 1.0 / g.dx;
  // dt * eps * dx (N x omega); omega carries 1/dx, N is dimensionless.
  const double scale = dt * epsilon * g.dx * invDx;
  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * std::size_t(ny);
  const float *pu = nu.ptr(), *pv = nv.ptr(), *pw = nw.ptr(), *pm = omegaMag.ptr();
  float *qu = fu.ptr(), *qv = fv.ptr(), *qw = fw.ptr();
  parallelBlocks(std::size_t(nz), kSlabGrain, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < ny; ++j) {
        const std::size_t row = nu.index(0, j, k);
        const bool inner = j > 0 && j < ny - 1 && k > 0 && k < nz - 1;
        for (int i = 0; i < nx; ++i) {
          const std::size_t idx = row + std::size_t(i);
          const bool interior = inner && i > 0 && i < nx - 1;
          // grad|omega| per unit index (the 1/dx cancels in N).
          const double gx = interior ? 0.5f * (pm[idx + 1] - pm[idx - 1]) : nodeDiff(pm, idx, i, nx, 1);
          const double gy = interior ? 0.5f * (pm[idx + sy] - pm[idx - sy]) : nodeDiff(pm, idx, j, ny, sy);
          const double gz = interior ? 0.5f * (pm[idx + sz] - pm[idx - sz]) : nodeDiff(pm, idx, k, nz, sz);
          const double gn = std::sqrt(gx * gx + gy * gy + gz * gz);
          const double den = std::max(gn, kConfinementGradFloor * double(pm[idx]));
          if (!(den > 0)) continue;
          float ox, oy, oz;
          if (interior) nodeCurlInterior(pu, pv, pw, idx, sy, sz, ox, oy, oz);
          else nodeCurl(pu, pv, pw, idx, i, j, k, nx, ny, nz, sy, sz, ox, oy, oz);
          const double Nx = gx / den, Ny = gy / den, Nz = gz / den;
          qu[idx] += float(scale * (Ny * oz - Nz * oy));
          qv[idx] += float(scale * (Nz * ox - Nx * oz));
          qw[idx] += float(scale * (Nx * oy - Ny * ox));
        }
      }
  });
}

void intermediateVelocity(const GridShape& g, const DomainBoundary& bc, double dt, AdvectionScheme scheme,
                          const VelocityForces& forces, Array3f& u, Array3f& v, Array3f& w,
                          NodeVelocityWorkspace& ws, const Array3u8* solidCells, const FaceWeights* closedFaces) {
  const bool mc = scheme == AdvectionScheme::MacCormack;
  const bool conf = forces.vorticityEpsilon != 0;
  ws.resize(g, mc, conf);
  averageFacesToNodes(g, u, v, w, ws.nu, ws.nv, ws.nw);
  // What the nodes cannot see moves with the flow on its own (see the header): r = u^n - A(N u^n),
  // advected semi-Lagrangian through u^n. Semi-Lagrangian, not MacCormack, even for a MacCormack
  // scene: these are grid-scale modes, and the interpolation's damping is what should act on them.
  // One scan for Solid cells per step (both zeroOwnedFaces passes below skip the kind test without any).
  const std::uint8_t solid = std::uint8_t(CellKind::Solid);
  if (solidCells && std::find(solidCells->data.begin(), solidCells->data.end(), solid) == solidCells->data.end())
    solidCells = nullptr;
  faceResidual(g, bc, u, v, w, ws.nu, ws.nv, ws.nw, ws.ru, ws.rv, ws.rw, solidCells, closedFaces);
  advectFaceComponent<0>(g, u, v, w, dt, ws.ru, ws.su);
  advectFaceComponent<1>(g, u, v, w, dt, ws.rv, ws.sv);
  advectFaceComponent<2>(g, u, v, w, dt, ws.rw, ws.sw);
  // Eq. 1 at the nodes: u* = u^n advected by itself, plus dt times the forces.
  advectNodeVelocity(g, dt, scheme, ws.nu, ws.nv, ws.nw, ws.au, ws.av, ws.aw, ws.bu, ws.bv, ws.bw);
  if (conf) {
    nodeVorticityMagnitude(g, ws.nu, ws.nv, ws.nw, ws.omega);
    addVorticityConfinementAtNodes(g, dt, forces.vorticityEpsilon, ws.nu, ws.nv, ws.nw, ws.omega, ws.au, ws.av,
                                   ws.aw);
  }
  addBuoyancyAtNodes(g, dt, forces, ws.au, ws.av, ws.aw);
  // du = u* - u^n at the nodes (the "scaled force" of section VIII).
  const std::size_t n = ws.au.size();
  parallelBlocks(n, std::size_t(1) << 16, [&](std::size_t b, std::size_t e) {
    float *a = ws.au.ptr(), *bb = ws.av.ptr(), *c = ws.aw.ptr();
    const float *x = ws.nu.ptr(), *y = ws.nv.ptr(), *z = ws.nw.ptr();
    for (std::size_t q = b; q < e; ++q) { a[q] -= x[q]; bb[q] -= y[q]; c[q] -= z[q]; }
  });
  addNodeDeltaToFaces(g, bc, ws.au, ws.av, ws.aw, u, v, w);
  // u* = u^n + A(du) + (SL(r) - r). The faces the boundary conditions own carry no residual and take
  // none: there r = SL(r) = 0.
  zeroOwnedFaces(g, bc, solidCells, closedFaces, ws.su, ws.sv, ws.sw);
  for (auto [f, r, sl] : {std::tuple{&u, &ws.ru, &ws.su}, std::tuple{&v, &ws.rv, &ws.sv}, std::tuple{&w, &ws.rw, &ws.sw}}) {
    float* pf = f->ptr();
    const float* pr = r->ptr();
    const float* ps = sl->ptr();
    parallelBlocks(f->size(), std::size_t(1) << 16, [&](std::size_t b, std::size_t e) {
      for (std::size_t q = b; q < e; ++q) pf[q] += ps[q] - pr[q];
    });
  }
}

}  // namespace mb
