#pragma once
// Test support: counts the pairs of a triangle mesh's triangles that share no vertex and intersect
// (an edge of one crosses the other), with the engine's spatial hash as the broad phase. Used by the
// cloth collision tests and the engine's drape test.
#include <array>
#include <vector>

#include "engine/dynamics/collision.h"

namespace mb::test {

inline double orient(const Vec3d& a, const Vec3d& b, const Vec3d& c, const Vec3d& d) {
  return (b - a).cross(c - a).dot(d - a);
}

// Segment pq crosses triangle abc (strictly: touching and coplanar contacts are not counted).
inline bool segmentCrossesTriangle(const Vec3d& p, const Vec3d& q, const Vec3d& a, const Vec3d& b, const Vec3d& c) {
  const double sp = orient(a, b, c, p), sq = orient(a, b, c, q);
  if (!((sp > 0 && sq < 0) || (sp < 0 && sq > 0))) return false;
  const double s1 = orient(p, q, a, b), s2 = orient(p, q, b, c), s3 = orient(p, q, c, a);
  return (s1 > 0 && s2 > 0 && s3 > 0) || (s1 < 0 && s2 < 0 && s3 < 0);
}

inline int selfIntersections(const std::vector<Vec3d>& x, const std::vector<std::array<int, 3>>& tris) {
  if (tris.empty()) return 0;
  std::vector<Vec3d> lo(tris.size()), hi(tris.size());
  double meanEdge = 0;
  for (std::size_t t = 0; t < tris.size(); ++t) {
    lo[t] = x[tris[t][0]].cwiseMin(x[tris[t][1]]).cwiseMin(x[tris[t][2]]);
    hi[t] = x[tris[t][0]].cwiseMax(x[tris[t][1]]).cwiseMax(x[tris[t][2]]);
    meanEdge += (hi[t] - lo[t]).norm();
  }
  SpatialHash h;
  buildSpatialHash(h, lo, hi, meanEdge / double(tris.size()));
  int count = 0;
  for (std::size_t t = 0; t < tris.size(); ++t) {
    const auto& A = tris[t];
    querySpatialHash(h, lo[t], hi[t], [&](int u) {
      if (std::size_t(u) <= t) return;
      const auto& B = tris[std::size_t(u)];
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
          if (A[i] == B[j]) return;
      bool hit = false;
      for (int k = 0; k < 3 && !hit; ++k) {
        hit = segmentCrossesTriangle(x[A[k]], x[A[(k + 1) % 3]], x[B[0]], x[B[1]], x[B[2]]) ||
              segmentCrossesTriangle(x[B[k]], x[B[(k + 1) % 3]], x[A[0]], x[A[1]], x[A[2]]);
      }
      count += hit;
    });
  }
  return count;
}

}  // namespace mb::test
