#include "engine/levelset/shape.h"

#include "engine/grid/interpolate.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace mb {

namespace {
double boxDistance(const Vec3d& q, const Vec3d& h) {
  const Vec3d d = q.cwiseAbs() - h;
  const double outside = d.cwiseMax(0.0).norm();
  const double inside = std::min(d.maxCoeff(), 0.0);
  return outside + inside;
}
}  // namespace

double signedDistance(const ShapeDef& s, const Vec3d& p) {
  switch (s.kind) {
    case ShapeKind::Sphere: return (p - s.center).norm() - s.radius;
    case ShapeKind::Box: return boxDistance(p - s.center, s.halfExtents);
    case ShapeKind::Cylinder: {
      const Vec3d q = p - s.center;
      const double h = q.dot(s.axis);
      const double rho = (q - h * s.axis).norm();
      const double dr = rho - s.radius, dh = std::abs(h) - s.halfHeight;
      return std::min(std::max(dr, dh), 0.0) + std::hypot(std::max(dr, 0.0), std::max(dh, 0.0));
    }
    case ShapeKind::Torus: {
      const Vec3d q = p - s.center;
      const double h = q.dot(s.axis);
      const double rho = (q - h * s.axis).norm();
      return std::hypot(rho - s.radius, h) - s.minorRadius;
    }
    case ShapeKind::Plane: return (p - s.center).dot(s.axis);
    case ShapeKind::Union: {
      double d = std::numeric_limits<double>::infinity();
      for (const auto& c : s.children) d = std::min(d, signedDistance(c, p));
      return d;
    }
    case ShapeKind::Intersection: {
      double d = -std::numeric_limits<double>::infinity();
      for (const auto& c : s.children) d = std::max(d, signedDistance(c, p));
      return d;
    }
    case ShapeKind::Difference: {
      if (s.children.empty()) return std::numeric_limits<double>::infinity();
      double d = signedDistance(s.children.front(), p);
      for (std::size_t i = 1; i < s.children.size(); ++i) d = std::max(d, -signedDistance(s.children[i], p));
      return d;
    }
    case ShapeKind::Mesh: {
      if (!s.mesh) return std::numeric_limits<double>::infinity();
      // Inside the sampled box: trilinear. Beyond it (outside the mesh, at least `band` cells from its
      // surface): the distance to the box's clamped point plus the value there, a bound that stays
      // continuous and positive.
      const ShapeMesh& m = *s.mesh;
      const Vec3d q = p - s.center;
      const Vec3d lo = m.grid.cellCenter(0, 0, 0), hi = m.grid.cellCenter(m.grid.nx - 1, m.grid.ny - 1, m.grid.nz - 1);
      const Vec3d c = q.cwiseMax(lo).cwiseMin(hi);
      return double(sampleCells(m.grid, m.phi, c)) + (q - c).norm();
    }
  }
  return std::numeric_limits<double>::infinity();
}

void shapeBounds(const ShapeDef& s, Vec3d& lo, Vec3d& hi) {
  const double inf = std::numeric_limits<double>::infinity();
  switch (s.kind) {
    case ShapeKind::Sphere: lo = s.center.array() - s.radius; hi = s.center.array() + s.radius; return;
    case ShapeKind::Box: lo = s.center - s.halfExtents; hi = s.center + s.halfExtents; return;
    case ShapeKind::Cylinder: {
      // Bounds of a disc of radius r normal to a: extent r*sqrt(1 - a_i^2) per axis, plus the half height.
      const Vec3d a = s.axis;
      const Vec3d ext = (s.radius * (Vec3d::Ones() - a.cwiseProduct(a)).cwiseMax(0.0).cwiseSqrt()) +
                        s.halfHeight * a.cwiseAbs();
      lo = s.center - ext; hi = s.center + ext; return;
    }
    case ShapeKind::Torus: {
      const Vec3d a = s.axis;
      const Vec3d ext = (s.radius + s.minorRadius) * (Vec3d::Ones() - a.cwiseProduct(a)).cwiseMax(0.0).cwiseSqrt() +
                        s.minorRadius * a.cwiseAbs();
      lo = s.center - ext; hi = s.center + ext; return;
    }
    case ShapeKind::Plane: {
      lo = Vec3d::Constant(-inf); hi = Vec3d::Constant(inf);
      // An axis-aligned plane bounds one side.
      for (int d = 0; d < 3; ++d) {
        if (std::abs(std::abs(s.axis[d]) - 1.0) < 1e-12) {
          if (s.axis[d] > 0) hi[d] = s.center[d]; else lo[d] = s.center[d];
        }
      }
      return;
    }
    case ShapeKind::Union: {
      lo = Vec3d::Constant(inf); hi = Vec3d::Constant(-inf);
      for (const auto& c : s.children) {
        Vec3d l, h; shapeBounds(c, l, h); lo = lo.cwiseMin(l); hi = hi.cwiseMax(h);
      }
      return;
    }
    case ShapeKind::Intersection: {
      lo = Vec3d::Constant(-inf); hi = Vec3d::Constant(inf);
      for (const auto& c : s.children) {
        Vec3d l, h; shapeBounds(c, l, h); lo = lo.cwiseMax(l); hi = hi.cwiseMin(h);
      }
      return;
    }
    case ShapeKind::Difference:
      if (s.children.empty()) { lo = Vec3d::Constant(inf); hi = Vec3d::Constant(-inf); return; }
      shapeBounds(s.children.front(), lo, hi);
      return;
    case ShapeKind::Mesh:
      if (!s.mesh) { lo = Vec3d::Constant(inf); hi = Vec3d::Constant(-inf); return; }
      lo = s.mesh->lo + s.center;
      hi = s.mesh->hi + s.center;
      return;
  }
}

namespace {
// How far signedDistance may exceed the true distance outside the shape. The primitives are exact, and
// min/max over children never exceed the distance to a union, an intersection or a difference (each
// child's |distance| is at most the true one, on its side). A mesh is trilinear in samples of its exact
// distance, which is 1-Lipschitz, so the interpolant differs from it by at most the distance to the
// farthest corner of a voxel, sqrt(3) voxels (float storage adds far less than that).
double distanceOverestimate(const ShapeDef& s) {
  double e = 0.0;
  if (s.kind == ShapeKind::Mesh && s.mesh) e = std::sqrt(3.0) * s.mesh->voxelSize;
  for (const ShapeDef& c : s.children) e = std::max(e, distanceOverestimate(c));
  return e;
}

// Cells [l, h] (inclusive, per axis): is any centre inside? The block's centres all lie within its half
// diagonal of the block's middle, so a middle farther outside than that (plus the overestimate) rules
// the block out; otherwise the longest axis is halved.
bool blockCovered(const ShapeDef& s, const GridShape& g, const int l[3], const int h[3], double slack) {
  if (l[0] == h[0] && l[1] == h[1] && l[2] == h[2]) return signedDistance(s, g.cellCenter(l[0], l[1], l[2])) <= 0.0;
  const Vec3d a = g.cellCenter(l[0], l[1], l[2]), b = g.cellCenter(h[0], h[1], h[2]);
  if (signedDistance(s, 0.5 * (a + b)) > 0.5 * (b - a).norm() + slack) return false;
  int d = 0;
  for (int e = 1; e < 3; ++e)
    if (h[e] - l[e] > h[d] - l[d]) d = e;
  const int mid = l[d] + (h[d] - l[d]) / 2;
  int h0[3] = {h[0], h[1], h[2]}, l1[3] = {l[0], l[1], l[2]};
  h0[d] = mid;
  l1[d] = mid + 1;
  return blockCovered(s, g, l, h0, slack) || blockCovered(s, g, l1, h, slack);
}
}  // namespace

bool coversACellCentre(const ShapeDef& s, const GridShape& g) {
  Vec3d lo, hi;
  shapeBounds(s, lo, hi);
  int l[3], h[3];
  for (int d = 0; d < 3; ++d) {
    const int n = d == 0 ? g.nx : d == 1 ? g.ny : g.nz;
    // Clamped in double before the conversion: a far shape's index would overflow an int.
    const double a = std::isfinite(lo[d]) ? (lo[d] - g.origin[d]) / g.dx - 0.5 : 0.0;
    const double b = std::isfinite(hi[d]) ? (hi[d] - g.origin[d]) / g.dx - 0.5 : n - 1.0;
    const double ca = std::ceil(a), fb = std::floor(b);
    if (!(ca <= fb) || ca > n - 1.0 || fb < 0.0) return false;
    l[d] = static_cast<int>(std::max(0.0, ca));
    h[d] = static_cast<int>(std::min(n - 1.0, fb));
  }
  // A tenth of a cell on top: rounding in the block middles' distances must not rule out a centre.
  return blockCovered(s, g, l, h, distanceOverestimate(s) + 0.1 * g.dx);
}

double shapeVolume(const ShapeDef& s) {
  constexpr double pi = std::numbers::pi;
  switch (s.kind) {
    case ShapeKind::Sphere: return 4.0 / 3.0 * pi * s.radius * s.radius * s.radius;
    case ShapeKind::Box: return 8.0 * s.halfExtents.prod();
    case ShapeKind::Cylinder: return pi * s.radius * s.radius * 2.0 * s.halfHeight;
    case ShapeKind::Torus: return 2.0 * pi * pi * s.radius * s.minorRadius * s.minorRadius;
    default: return -1.0;
  }
}

const char* shapeKindName(ShapeKind k) {
  switch (k) {
    case ShapeKind::Sphere: return "sphere";
    case ShapeKind::Box: return "box";
    case ShapeKind::Cylinder: return "cylinder";
    case ShapeKind::Torus: return "torus";
    case ShapeKind::Plane: return "plane";
    case ShapeKind::Union: return "union";
    case ShapeKind::Intersection: return "intersection";
    case ShapeKind::Difference: return "difference";
    case ShapeKind::Mesh: return "mesh";
  }
  return "?";
}

}  // namespace mb
