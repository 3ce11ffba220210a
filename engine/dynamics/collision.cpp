// Cloth collisions (Bridson, Fedkiw, Anderson 2002, "BFA02"): obstacles, proximity repulsion,
// continuous collision detection and impact zones. See collision.h for the order of the passes.
#include "engine/dynamics/collision.h"

#include <tbb/parallel_for.h>

#include <Eigen/Dense>
#include <algorithm>
#include <limits>
#include <numbers>
#include <numeric>

#include "engine/core/parallel.h"

namespace mb {

PointTriangleClosest closestPointTriangle(const Vec3d& p, const Vec3d& a, const Vec3d& b, const Vec3d& c) {
  // Voronoi regions of the triangle's vertices, edges and face, in that order.
  PointTriangleClosest r;
  const Vec3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  auto done = [&](double u, double v, double w) {
    r.bary = {u, v, w};
    r.distance = (p - (u * a + v * b + w * c)).norm();
    return r;
  };
  if (d1 <= 0 && d2 <= 0) return done(1, 0, 0);
  const Vec3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return done(0, 1, 0);
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double t = d1 / (d1 - d3);
    return done(1 - t, t, 0);
  }
  const Vec3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return done(0, 0, 1);
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double t = d2 / (d2 - d6);
    return done(1 - t, 0, t);
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double t = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return done(0, 1 - t, t);
  }
  const double denom = va + vb + vc;
  if (!(std::abs(denom) > 0)) return done(1, 0, 0);  // degenerate triangle: its first vertex
  const double v = vb / denom, w = vc / denom;
  return done(1 - v - w, v, w);
}

SegmentClosest closestSegmentSegment(const Vec3d& a0, const Vec3d& a1, const Vec3d& b0, const Vec3d& b1) {
  // Minimise |a0 + s d1 - b0 - t d2|^2 over the unit square: clamp s, solve t, re-clamp s.
  const Vec3d d1 = a1 - a0, d2 = b1 - b0, r = a0 - b0;
  const double aa = d1.squaredNorm(), ee = d2.squaredNorm(), f = d2.dot(r);
  const double tiny = 1e-30;
  double s = 0, t = 0;
  if (aa <= tiny && ee <= tiny) {
    s = t = 0;
  } else if (aa <= tiny) {
    t = std::clamp(f / ee, 0.0, 1.0);
  } else {
    const double c = d1.dot(r);
    if (ee <= tiny) {
      s = std::clamp(-c / aa, 0.0, 1.0);
    } else {
      const double b = d1.dot(d2), denom = aa * ee - b * b;
      s = denom > 1e-14 * aa * ee ? std::clamp((b * f - c * ee) / denom, 0.0, 1.0) : 0.0;
      t = (b * s + f) / ee;
      if (t < 0) {
        t = 0;
        s = std::clamp(-c / aa, 0.0, 1.0);
      } else if (t > 1) {
        t = 1;
        s = std::clamp((b - c) / aa, 0.0, 1.0);
      }
    }
  }
  SegmentClosest out;
  out.s = s;
  out.t = t;
  out.distance = ((a0 + s * d1) - (b0 + t * d2)).norm();
  return out;
}

namespace {

// Times in [0, 1] where the four points can be coplanar (BFA02 section 6: the cubic
// (x21 + t v21) x (x31 + t v31) . (x41 + t v41) = 0), plus its critical points and the end of the
// step where the cubic comes within tol of zero. Sorted ascending.
int coplanarCandidates(const std::array<Vec3d, 4>& x0, const std::array<Vec3d, 4>& x1, double tol, double* out) {
  const Vec3d a = x0[1] - x0[0], b = x0[2] - x0[0], c = x0[3] - x0[0];
  const Vec3d da = (x1[1] - x1[0]) - a, db = (x1[2] - x1[0]) - b, dc = (x1[3] - x1[0]) - c;
  const double k0 = a.cross(b).dot(c);
  const double k1 = (da.cross(b) + a.cross(db)).dot(c) + a.cross(b).dot(dc);
  const double k2 = da.cross(db).dot(c) + (da.cross(b) + a.cross(db)).dot(dc);
  const double k3 = da.cross(db).dot(dc);
  auto f = [&](double t) { return ((k3 * t + k2) * t + k1) * t + k0; };
  int n = 0;
  double L = 0;
  for (int i = 0; i < 4; ++i) L = std::max({L, (x0[i] - x0[0]).norm(), (x1[i] - x0[0]).norm()});
  const double scale = L * L * L;
  // Coplanar throughout (a flat sheet moving in its plane): nothing passes through anything; overlap
  // within the plane is what the proximity thickness prevents, as in BFA02.
  if (std::max({std::abs(k0), std::abs(k1), std::abs(k2), std::abs(k3)}) <= 1e-12 * scale) return 0;
  // No sign change of the cubic's Bernstein coefficients on [0, 1]: never coplanar, no crossing.
  const double b1 = k0 + k1 / 3, b2 = k0 + (2 * k1 + k2) / 3, b3 = k0 + k1 + k2 + k3;
  const double nearZero = 1e-9 * scale;
  if ((k0 > nearZero && b1 > nearZero && b2 > nearZero && b3 > nearZero) ||
      (k0 < -nearZero && b1 < -nearZero && b2 < -nearZero && b3 < -nearZero))
    return 0;
  double split[4];
  int ns = 0;
  split[ns++] = 0;
  // Critical points of the cubic: 3 k3 t^2 + 2 k2 t + k1 = 0.
  double crit[2];
  int nc = 0;
  if (std::abs(k3) > 1e-14 * scale) {
    const double disc = k2 * k2 - 3 * k3 * k1;
    if (disc >= 0) {
      const double sq = std::sqrt(disc);
      crit[nc++] = (-k2 - sq) / (3 * k3);
      crit[nc++] = (-k2 + sq) / (3 * k3);
    }
  } else if (std::abs(k2) > 1e-14 * scale) {
    crit[nc++] = -k1 / (2 * k2);
  }
  std::sort(crit, crit + nc);
  for (int i = 0; i < nc; ++i)
    if (crit[i] > 0 && crit[i] < 1) split[ns++] = crit[i];
  split[ns++] = 1;
  // On each monotone piece, a sign change brackets exactly one root: bisect it.
  for (int i = 0; i + 1 < ns; ++i) {
    double lo = split[i], hi = split[i + 1];
    double flo = f(lo), fhi = f(hi);
    if (flo == 0) { out[n++] = lo; continue; }
    if ((flo < 0) == (fhi < 0)) continue;
    for (int it = 0; it < 60 && hi - lo > 1e-13; ++it) {
      const double mid = 0.5 * (lo + hi), fm = f(mid);
      if ((fm < 0) == (flo < 0)) { lo = mid; flo = fm; } else { hi = mid; }
    }
    out[n++] = hi;
  }
  // Tangent contacts (a double root the bisection cannot see) and an end of step within tol of the
  // plane: |f| = 2 area * distance to the plane <= L^2 tol.
  for (int i = 1; i + 1 < ns; ++i)
    if (std::abs(f(split[i])) <= L * L * tol) out[n++] = split[i];
  if (std::abs(f(1.0)) <= L * L * tol) out[n++] = 1;
  std::sort(out, out + n);
  return n;
}

inline Vec3d lerp(const Vec3d& a, const Vec3d& b, double t) { return a + t * (b - a); }

// Orients the contact normal from the second group to the first by the side they start on, and keeps
// the contact only if they approach along it.
bool orientApproaching(const std::array<Vec3d, 4>& x0, const std::array<Vec3d, 4>& x1, Impact& im) {
  Vec3d r0 = Vec3d::Zero(), vrel = Vec3d::Zero();
  for (int i = 0; i < 4; ++i) {
    r0 += im.w[i] * x0[i];
    vrel += im.w[i] * (x1[i] - x0[i]);
  }
  const double side = r0.dot(im.normal);
  // Starting exactly in the plane, either side is as good: any motion leaves it, no collision.
  if (side == 0) return false;
  if (side < 0) im.normal = -im.normal;
  return vrel.dot(im.normal) < 0;
}

}  // namespace

namespace {

// The narrow phase shared by both primitive pairs (BFA02 section 6): at each candidate time of
// coplanarity, in order, the closest points of the two primitives (closest(points at t) -> {distance,
// weights w, unnormalised normal}) decide a hit: within tol, and the two groups approaching.
struct FeatureClosest {
  double distance;
  std::array<double, 4> w;
  Vec3d normal;
};

template <class Closest>
Impact sweptImpact(const std::array<Vec3d, 4>& x0, const std::array<Vec3d, 4>& x1, double tol, const Closest& closest) {
  double ts[12];
  const int n = coplanarCandidates(x0, x1, tol, ts);
  for (int i = 0; i < n; ++i) {
    const double t = ts[i];
    const std::array<Vec3d, 4> xt{lerp(x0[0], x1[0], t), lerp(x0[1], x1[1], t), lerp(x0[2], x1[2], t),
                                  lerp(x0[3], x1[3], t)};
    const FeatureClosest cl = closest(xt);
    if (cl.distance > tol || cl.normal.squaredNorm() == 0) continue;
    Impact im;
    im.time = t;
    im.w = cl.w;
    im.normal = cl.normal.normalized();
    if (!orientApproaching(x0, x1, im)) continue;
    im.hit = true;
    return im;
  }
  return {};
}

}  // namespace

Impact pointTriangleImpact(const std::array<Vec3d, 4>& x0, const std::array<Vec3d, 4>& x1, double tol) {
  return sweptImpact(x0, x1, tol, [](const std::array<Vec3d, 4>& x) {
    const PointTriangleClosest cl = closestPointTriangle(x[0], x[1], x[2], x[3]);
    // The triangle's normal; for a degenerate triangle the direction between the closest points.
    Vec3d nrm = (x[2] - x[1]).cross(x[3] - x[1]);
    if (nrm.squaredNorm() == 0) nrm = x[0] - (cl.bary[0] * x[1] + cl.bary[1] * x[2] + cl.bary[2] * x[3]);
    return FeatureClosest{cl.distance, {1, -cl.bary[0], -cl.bary[1], -cl.bary[2]}, nrm};
  });
}

Impact edgeEdgeImpact(const std::array<Vec3d, 4>& x0, const std::array<Vec3d, 4>& x1, double tol) {
  return sweptImpact(x0, x1, tol, [](const std::array<Vec3d, 4>& x) {
    const SegmentClosest cl = closestSegmentSegment(x[0], x[1], x[2], x[3]);
    // The normal of both edges; for parallel edges the direction between the closest points.
    Vec3d nrm = (x[1] - x[0]).cross(x[3] - x[2]);
    if (nrm.squaredNorm() <= 1e-20 * (x[1] - x[0]).squaredNorm() * (x[3] - x[2]).squaredNorm())
      nrm = (x[0] + cl.s * (x[1] - x[0])) - (x[2] + cl.t * (x[3] - x[2]));
    return FeatureClosest{cl.distance, {1 - cl.s, cl.s, -(1 - cl.t), -cl.t}, nrm};
  });
}

void buildSpatialHash(SpatialHash& h, const std::vector<Vec3d>& lo, const std::vector<Vec3d>& hi, double minCell) {
  const std::size_t n = lo.size();
  h.lo = lo;
  h.hi = hi;
  double ext = 0;
  for (std::size_t i = 0; i < n; ++i) ext = std::max(ext, (hi[i] - lo[i]).maxCoeff());
  h.maxExtent = ext;
  h.cell = std::max(ext, minCell);
  if (!(h.cell > 0)) h.cell = 1;
  std::uint32_t size = 1;
  while (size < 2 * n) size <<= 1;
  h.mask = size - 1;
  h.key.resize(n);
  h.bucketOf.resize(n);
  h.bucketStart.assign(std::size_t(size) + 2, 0);
  for (std::size_t i = 0; i < n; ++i) {
    h.key[i] = (lo[i] / h.cell).array().floor().cast<int>();
    h.bucketOf[i] = spatialHashBucket(h.key[i], h.mask);
    h.bucketStart[h.bucketOf[i] + 2]++;
  }
  for (std::size_t b = 2; b < h.bucketStart.size(); ++b) h.bucketStart[b] += h.bucketStart[b - 1];
  h.items.resize(n);
  // Counting sort in box order: bucketStart[b + 1] is the fill cursor of bucket b, then its end.
  for (std::size_t i = 0; i < n; ++i) h.items[h.bucketStart[h.bucketOf[i] + 1]++] = int(i);
  h.itemLo.resize(n);
  h.itemHi.resize(n);
  h.itemKey.resize(n);
  for (std::size_t s = 0; s < n; ++s) {
    const int i = h.items[s];
    h.itemLo[s] = lo[i];
    h.itemHi[s] = hi[i];
    h.itemKey[s] = h.key[i];
  }
}

void buildBoxTree(BoxTree& t, const std::vector<Vec3d>& centres, int leafSize) {
  const int n = int(centres.size());
  leafSize = std::max(leafSize, 1);
  t.order.resize(n);
  std::iota(t.order.begin(), t.order.end(), 0);
  t.nodes.clear();
  t.nodes.reserve(std::size_t(2 * (n / leafSize + 1)));
  if (n == 0) {
    t.lo.clear();
    t.hi.clear();
    return;
  }
  // Preorder, depth first with an explicit stack: a node is pushed before its children.
  struct Range {
    int node, first, count;
  };
  std::vector<Range> stack;
  t.nodes.push_back({0, n, -1, -1});
  stack.push_back({0, 0, n});
  while (!stack.empty()) {
    const Range r = stack.back();
    stack.pop_back();
    if (r.count <= leafSize) continue;
    Vec3d lo = centres[t.order[r.first]], hi = lo;
    for (int k = r.first; k < r.first + r.count; ++k) {
      lo = lo.cwiseMin(centres[t.order[k]]);
      hi = hi.cwiseMax(centres[t.order[k]]);
    }
    int axis;
    (hi - lo).maxCoeff(&axis);
    const int half = r.count / 2;
    // Ties broken by id: the split, hence the tree, does not depend on the library's nth_element.
    std::nth_element(t.order.begin() + r.first, t.order.begin() + r.first + half, t.order.begin() + r.first + r.count,
                     [&](int a, int b) {
                       return centres[a][axis] < centres[b][axis] || (centres[a][axis] == centres[b][axis] && a < b);
                     });
    const int left = int(t.nodes.size());
    t.nodes.push_back({r.first, half, -1, -1});
    const int right = int(t.nodes.size());
    t.nodes.push_back({r.first + half, r.count - half, -1, -1});
    t.nodes[r.node].left = left;
    t.nodes[r.node].right = right;
    stack.push_back({right, r.first + half, r.count - half});
    stack.push_back({left, r.first, half});
  }
  t.lo.resize(t.nodes.size());
  t.hi.resize(t.nodes.size());
}

void refitBoxTree(BoxTree& t, const std::vector<Vec3d>& lo, const std::vector<Vec3d>& hi) {
  const std::size_t n = t.order.size();
  t.itemLo.resize(n);
  t.itemHi.resize(n);
  for (std::size_t k = 0; k < n; ++k) {
    t.itemLo[k] = lo[t.order[k]];
    t.itemHi[k] = hi[t.order[k]];
  }
  // Children come after their parent: one backward sweep refits bottom-up.
  for (std::size_t i = t.nodes.size(); i-- > 0;) {
    const BoxTree::Node& nd = t.nodes[i];
    if (nd.left < 0) {
      Vec3d a = t.itemLo[nd.first], b = t.itemHi[nd.first];
      for (int k = nd.first + 1; k < nd.first + nd.count; ++k) {
        a = a.cwiseMin(t.itemLo[k]);
        b = b.cwiseMax(t.itemHi[k]);
      }
      t.lo[i] = a;
      t.hi[i] = b;
    } else {
      t.lo[i] = t.lo[nd.left].cwiseMin(t.lo[nd.right]);
      t.hi[i] = t.hi[nd.left].cwiseMax(t.hi[nd.right]);
    }
  }
}

namespace {

inline bool boxesOverlap(const Vec3d& alo, const Vec3d& ahi, const Vec3d& blo, const Vec3d& bhi) {
  return (alo.array() <= bhi.array()).all() && (blo.array() <= ahi.array()).all();
}

// Descends node pairs (a of ta, b of tb) whose boxes overlap; with self (ta == tb) a node against
// itself reports each unordered pair of its items once. f(item of ta, item of tb).
template <class F>
void traverse(const BoxTree& ta, int a, const BoxTree& tb, int b, bool self, const F& f,
              const std::uint8_t* flat = nullptr) {
  if (self && a == b) {
    if (flat && flat[a]) return;  // a flat patch cannot collide with itself (normal cones, see below)
    const BoxTree::Node& nd = ta.nodes[a];
    if (nd.left < 0) {
      for (int i = nd.first; i < nd.first + nd.count; ++i)
        for (int j = i + 1; j < nd.first + nd.count; ++j)
          if (boxesOverlap(ta.itemLo[i], ta.itemHi[i], ta.itemLo[j], ta.itemHi[j])) f(ta.order[i], ta.order[j]);
      return;
    }
    traverse(ta, nd.left, tb, nd.left, true, f, flat);
    traverse(ta, nd.right, tb, nd.right, true, f, flat);
    traverse(ta, nd.left, tb, nd.right, false, f);
    return;
  }
  if (!boxesOverlap(ta.lo[a], ta.hi[a], tb.lo[b], tb.hi[b])) return;
  const BoxTree::Node& na = ta.nodes[a];
  const BoxTree::Node& nb = tb.nodes[b];
  if (na.left < 0 && nb.left < 0) {
    for (int i = na.first; i < na.first + na.count; ++i) {
      if (!boxesOverlap(ta.itemLo[i], ta.itemHi[i], tb.lo[b], tb.hi[b])) continue;
      for (int j = nb.first; j < nb.first + nb.count; ++j)
        if (boxesOverlap(ta.itemLo[i], ta.itemHi[i], tb.itemLo[j], tb.itemHi[j])) f(ta.order[i], tb.order[j]);
    }
    return;
  }
  // Split the node with more items (a leaf never splits).
  if (nb.left < 0 || (na.left >= 0 && na.count >= nb.count)) {
    traverse(ta, na.left, tb, b, false, f);
    traverse(ta, na.right, tb, b, false, f);
  } else {
    traverse(ta, a, tb, nb.left, false, f);
    traverse(ta, a, tb, nb.right, false, f);
  }
}

// Splits the traversal from (a, b) into independent node pairs, breadth first, until there are
// enough for the threads (or nothing left to split): the same list at any thread count.
void splitTraversal(const BoxTree& ta, const BoxTree& tb, bool self, ClothCollisionWorkspace& ws,
                    const std::uint8_t* flat = nullptr) {
  using NP = ClothCollisionWorkspace::NodePair;
  ws.tasks.clear();
  if (ta.nodes.empty() || tb.nodes.empty()) return;
  ws.tasks.push_back({0, 0, self});
  for (int round = 0; round < 24 && ws.tasks.size() < 512; ++round) {
    ws.nextTasks.clear();
    bool split = false;
    for (const NP& t : ws.tasks) {
      const BoxTree::Node& na = ta.nodes[t.a];
      const BoxTree::Node& nb = tb.nodes[t.b];
      if (t.self) {
        if (flat && flat[t.a]) continue;
        if (na.left < 0) { ws.nextTasks.push_back(t); continue; }
        ws.nextTasks.push_back({na.left, na.left, true});
        ws.nextTasks.push_back({na.right, na.right, true});
        ws.nextTasks.push_back({na.left, na.right, false});
        split = true;
        continue;
      }
      if (!boxesOverlap(ta.lo[t.a], ta.hi[t.a], tb.lo[t.b], tb.hi[t.b])) continue;
      if (na.left < 0 && nb.left < 0) { ws.nextTasks.push_back(t); continue; }
      split = true;
      if (nb.left < 0 || (na.left >= 0 && na.count >= nb.count)) {
        ws.nextTasks.push_back({na.left, t.b, false});
        ws.nextTasks.push_back({na.right, t.b, false});
      } else {
        ws.nextTasks.push_back({t.a, nb.left, false});
        ws.nextTasks.push_back({t.a, nb.right, false});
      }
    }
    ws.tasks.swap(ws.nextTasks);
    if (!split) break;
  }
}

}  // namespace

void overlappingPairs(const BoxTree& ta, const BoxTree& tb, bool self, const std::function<void(int, int)>& f) {
  if (ta.nodes.empty() || tb.nodes.empty()) return;
  traverse(ta, 0, tb, 0, self, f);
}

std::vector<std::array<int, 2>> triangleEdges(const std::vector<std::array<int, 3>>& tris) {
  std::vector<std::array<int, 2>> e;
  e.reserve(tris.size() * 3);
  for (const auto& t : tris)
    for (int k = 0; k < 3; ++k) {
      const int a = t[k], b = t[(k + 1) % 3];
      e.push_back({std::min(a, b), std::max(a, b)});
    }
  std::sort(e.begin(), e.end());
  e.erase(std::unique(e.begin(), e.end()), e.end());
  return e;
}

double obstacleDistance(const std::vector<ShapeDef>& obstacles, const Vec3d& p) {
  double d = std::numeric_limits<double>::infinity();
  for (const ShapeDef& s : obstacles) d = std::min(d, signedDistance(s, p));
  return d;
}

namespace {

// Runs fn(i, out) for i in [0, n) in fixed blocks, each into its own vector, then concatenates the
// blocks in order: the output does not depend on the thread count.
template <class T, class Fn>
void gatherBlocks(std::size_t n, std::size_t grain, std::vector<std::vector<T>>& blocks, std::vector<T>& out,
                  const Fn& fn) {
  grain = std::max<std::size_t>(grain, 1);
  const std::size_t nb = (n + grain - 1) / grain;
  if (blocks.size() < nb) blocks.resize(nb);
  parallelFor(nb, [&](std::size_t b) {
    std::vector<T>& o = blocks[b];
    o.clear();
    const std::size_t lo = b * grain, hi = std::min(n, lo + grain);
    for (std::size_t i = lo; i < hi; ++i) fn(i, o);
  });
  out.clear();
  for (std::size_t b = 0; b < nb; ++b) out.insert(out.end(), blocks[b].begin(), blocks[b].end());
}

bool shares(const std::array<int, 3>& t, int v) { return t[0] == v || t[1] == v || t[2] == v; }

// Normal cones (Volino and Magnenat-Thalmann 1994, "Efficient self-collision detection on smoothly
// discretized surface animations"): a connected patch whose normals all lie within less than 90 degrees
// of one direction cannot intersect itself (their contour condition is left out, as in Provot 1997: the
// tree's patches are compact pieces of the sheet, which barely stretches in its plane). Over a step the
// normal of a triangle whose corners move linearly is the quadratic (1-t)^2 n0 + t (1-t) m + t^2 n1
// (n0 = a x b at the start, n1 = a' x b' at the end, m = a x b' + a' x b for edges a, b), so it stays in
// the cone of n0, m and n1: those three bound the triangle at every time of the step.
// Flat angle: below 90 degrees by a margin for the contour condition and rounding.
constexpr double kFlatConeAngle = 0.45 * std::numbers::pi;

// The cones of the triangle tree for trajectories x0 -> x1. With `update`, the cones hold those of
// the end points ws.coneX1 (the same x0) and only the triangles with a moved end point, and the nodes
// above them, are recomputed (a later collision pass changes the velocities of a few vertices).
void computeNormalCones(const std::vector<Vec3d>& x0, const std::vector<Vec3d>& x1,
                        const std::vector<std::array<int, 3>>& tris, std::size_t grain, bool update,
                        ClothCollisionWorkspace& ws) {
  const std::size_t nt = tris.size(), nv = x1.size();
  const BoxTree& tree = ws.triTree;
  update = update && ws.coneX1.size() == nv && ws.coneAxis.size() == tree.nodes.size() && ws.triNormal[0].size() == nt;
  for (auto& c : ws.triNormal) c.resize(nt);
  ws.triDirty.resize(nt);
  ws.vertexMoved.resize(nv);
  if (update)
    parallelBlocks(nv, grain, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) ws.vertexMoved[i] = x1[i] != ws.coneX1[i];
    });
  parallelBlocks(nt, grain, [&](std::size_t b, std::size_t e) {
    for (std::size_t t = b; t < e; ++t) {
      const auto& tr = tris[t];
      ws.triDirty[t] = !update || ws.vertexMoved[tr[0]] || ws.vertexMoved[tr[1]] || ws.vertexMoved[tr[2]];
      if (!ws.triDirty[t]) continue;
      const Vec3d a = x0[tr[1]] - x0[tr[0]], c = x0[tr[2]] - x0[tr[0]];
      const Vec3d a1 = x1[tr[1]] - x1[tr[0]], c1 = x1[tr[2]] - x1[tr[0]];
      const Vec3d n[3] = {a.cross(c), a.cross(c1) + a1.cross(c), a1.cross(c1)};
      for (int k = 0; k < 3; ++k) {
        const double len = n[k].norm();
        // A zero start or end normal (a collapsed triangle) bounds nothing: mark it with a NaN.
        ws.triNormal[k][t] = len > 0 ? Vec3d(n[k] / len) : (k == 1 ? Vec3d::Zero() : Vec3d::Constant(std::nan("")));
      }
    }
  });
  ws.coneAxis.resize(tree.nodes.size());
  ws.coneAngle.resize(tree.nodes.size());
  ws.nodeDirty.resize(tree.nodes.size());
  const double pi = std::numbers::pi;
  // Leaves in parallel (most of the work), then the inner nodes bottom-up.
  parallelBlocks(ws.leafNodes.size(), grain, [&](std::size_t b, std::size_t e) {
    for (std::size_t l = b; l < e; ++l) {
      const std::size_t i = std::size_t(ws.leafNodes[l]);
      const BoxTree::Node& nd = tree.nodes[i];
      bool dirty = false;
      for (int k = nd.first; k < nd.first + nd.count; ++k) dirty = dirty || ws.triDirty[std::size_t(tree.order[k])];
      ws.nodeDirty[i] = dirty;
      if (!dirty) continue;
      Vec3d axis = Vec3d::Zero();
      for (int k = nd.first; k < nd.first + nd.count; ++k)
        for (int c = 0; c < 3; ++c) axis += ws.triNormal[c][std::size_t(tree.order[k])];
      const double len = axis.norm();
      double half = pi;
      if (len > 1e-12) {
        axis /= len;
        double minCos = 1;
        for (int k = nd.first; k < nd.first + nd.count; ++k)
          for (int c = 0; c < 3; ++c) {
            const Vec3d& n = ws.triNormal[c][std::size_t(tree.order[k])];
            if (n.squaredNorm() > 0) minCos = std::min(minCos, axis.dot(n));
          }
        half = std::acos(std::clamp(minCos, -1.0, 1.0));
      }
      ws.coneAxis[i] = axis;
      ws.coneAngle[i] = std::isnan(half) ? pi : half;
    }
  });
  auto angle = [](const Vec3d& a, const Vec3d& b) { return std::acos(std::clamp(a.dot(b), -1.0, 1.0)); };
  for (std::size_t i = tree.nodes.size(); i-- > 0;) {
    const BoxTree::Node& nd = tree.nodes[i];
    if (nd.left < 0) continue;
    ws.nodeDirty[i] = ws.nodeDirty[std::size_t(nd.left)] || ws.nodeDirty[std::size_t(nd.right)];
    if (!ws.nodeDirty[i]) continue;
    const Vec3d sum = ws.coneAxis[nd.left] + ws.coneAxis[nd.right];
    const double len = sum.norm();
    Vec3d axis = Vec3d::Zero();
    double half = pi;
    if (len > 1e-12 && ws.coneAngle[nd.left] < pi && ws.coneAngle[nd.right] < pi) {
      axis = sum / len;
      half = std::max(angle(axis, ws.coneAxis[nd.left]) + ws.coneAngle[nd.left],
                      angle(axis, ws.coneAxis[nd.right]) + ws.coneAngle[nd.right]);
    }
    ws.coneAxis[i] = axis;
    ws.coneAngle[i] = std::isnan(half) ? pi : std::min(half, pi);
  }
  ws.coneX1 = x1;
}

// Whether the patches whose self tests were skipped are still flat for the trajectories x0 -> x1.
bool culledStillFlat(const std::vector<Vec3d>& x0, const std::vector<Vec3d>& x1,
                     const std::vector<std::array<int, 3>>& tris, std::size_t grain, ClothCollisionWorkspace& ws) {
  if (ws.culledNodes.empty()) return true;
  computeNormalCones(x0, x1, tris, grain, true, ws);
  for (int nd : ws.culledNodes)
    if (!(ws.coneAngle[std::size_t(nd)] < kFlatConeAngle)) return false;
  return true;
}

// Candidate point-triangle and edge-edge pairs whose boxes over the step, x0 -> x1 and grown by
// `pad`, overlap (BFA02 section 6 broad phase). Adjacent primitives (sharing a vertex) are skipped.
// One tree over the triangles (built when the mesh changes, refit here) is traversed against itself;
// each overlapping pair of triangles tests the vertices and edges each represents against the other,
// and the self tests of flat patches are skipped (normal cones). The traversal runs as independent node
// pairs whose outputs are concatenated in a fixed order.
void candidatePairs(const std::vector<Vec3d>& x0, const std::vector<Vec3d>& x1,
                    const std::vector<std::array<int, 3>>& tris, const std::vector<std::array<int, 2>>& edges,
                    double pad, std::size_t grain, ClothCollisionWorkspace& ws) {
  using Pair = ClothCollisionWorkspace::Pair;
  const std::size_t nv = x0.size(), ne = edges.size(), nt = tris.size();
  if (ws.treeTris != tris || ws.treeEdges != edges) {
    std::vector<Vec3d> c(nt);
    for (std::size_t t = 0; t < nt; ++t) c[t] = (x0[tris[t][0]] + x0[tris[t][1]] + x0[tris[t][2]]) / 3.0;
    buildBoxTree(ws.triTree, c);
    ws.leafNodes.clear();
    for (std::size_t i = 0; i < ws.triTree.nodes.size(); ++i)
      if (ws.triTree.nodes[i].left < 0) ws.leafNodes.push_back(int(i));
    // Representatives: a vertex or edge belongs to the first triangle that holds it.
    std::vector<int> vOwner(nv, -1), eOwner(ne, -1);
    for (std::size_t t = 0; t < nt; ++t)
      for (int k = 0; k < 3; ++k) {
        const int a = tris[t][k], b = tris[t][(k + 1) % 3];
        if (vOwner[std::size_t(a)] < 0) vOwner[std::size_t(a)] = int(t);
        const std::array<int, 2> key{std::min(a, b), std::max(a, b)};
        const auto it = std::lower_bound(edges.begin(), edges.end(), key);
        if (it != edges.end() && *it == key && eOwner[std::size_t(it - edges.begin())] < 0)
          eOwner[std::size_t(it - edges.begin())] = int(t);
      }
    auto csr = [nt](const std::vector<int>& owner, std::vector<int>& start, std::vector<int>& items) {
      start.assign(nt + 1, 0);
      for (int o : owner)
        if (o >= 0) start[std::size_t(o) + 1]++;
      for (std::size_t t = 0; t < nt; ++t) start[t + 1] += start[t];
      items.resize(std::size_t(start[nt]));
      std::vector<int> cur(start.begin(), start.end() - 1);
      for (std::size_t i = 0; i < owner.size(); ++i)
        if (owner[i] >= 0) items[std::size_t(cur[std::size_t(owner[i])]++)] = int(i);
    };
    csr(vOwner, ws.repVertStart, ws.repVert);
    csr(eOwner, ws.repEdgeStart, ws.repEdge);
    // The cone test holds for connected patches only (two parallel sheets are each flat): a node is
    // connected if its children are and share a vertex; a leaf if its triangles link up by vertices.
    const BoxTree& tree = ws.triTree;
    ws.connected.assign(tree.nodes.size(), 0);
    std::vector<int> stamp(nv, -1);
    auto touches = [&](int first, int count, int firstB, int countB, int mark) {
      for (int k = first; k < first + count; ++k)
        for (int v : tris[std::size_t(tree.order[std::size_t(k)])]) stamp[std::size_t(v)] = mark;
      for (int k = firstB; k < firstB + countB; ++k)
        for (int v : tris[std::size_t(tree.order[std::size_t(k)])])
          if (stamp[std::size_t(v)] == mark) return true;
      return false;
    };
    int mark = 0;
    for (std::size_t i = tree.nodes.size(); i-- > 0;) {
      const BoxTree::Node& nd = tree.nodes[i];
      if (nd.left >= 0) {
        const BoxTree::Node& l = tree.nodes[std::size_t(nd.left)];
        const BoxTree::Node& r = tree.nodes[std::size_t(nd.right)];
        ws.connected[i] = ws.connected[std::size_t(nd.left)] && ws.connected[std::size_t(nd.right)] &&
                          touches(l.first, l.count, r.first, r.count, mark++);
        continue;
      }
      // Leaf: grow the set linked to its first triangle until nothing joins.
      std::uint32_t linked = 1;
      for (bool grew = true; grew;) {
        grew = false;
        for (int a = 0; a < nd.count; ++a) {
          if (linked >> a & 1) continue;
          for (int b = 0; b < nd.count && !(linked >> a & 1); ++b)
            if ((linked >> b & 1) && touches(nd.first + a, 1, nd.first + b, 1, mark++)) {
              linked |= 1u << a;
              grew = true;
            }
        }
      }
      ws.connected[i] = linked == (std::uint32_t(1) << nd.count) - 1;
    }
    ws.treeTris = tris;
    ws.treeEdges = edges;
  }
  ws.boxLo.resize(nv);
  ws.boxHi.resize(nv);
  parallelBlocks(nv, grain, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {
      ws.boxLo[i] = x0[i].cwiseMin(x1[i]).array() - pad;
      ws.boxHi[i] = x0[i].cwiseMax(x1[i]).array() + pad;
    }
  });
  ws.edgeLo.resize(ne);
  ws.edgeHi.resize(ne);
  parallelBlocks(ne, grain, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {
      ws.edgeLo[i] = ws.boxLo[edges[i][0]].cwiseMin(ws.boxLo[edges[i][1]]);
      ws.edgeHi[i] = ws.boxHi[edges[i][0]].cwiseMax(ws.boxHi[edges[i][1]]);
    }
  });
  ws.triLo.resize(nt);
  ws.triHi.resize(nt);
  parallelBlocks(nt, grain, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {
      const auto& tr = tris[i];
      ws.triLo[i] = ws.boxLo[tr[0]].cwiseMin(ws.boxLo[tr[1]]).cwiseMin(ws.boxLo[tr[2]]);
      ws.triHi[i] = ws.boxHi[tr[0]].cwiseMax(ws.boxHi[tr[1]]).cwiseMax(ws.boxHi[tr[2]]);
    }
  });
  refitBoxTree(ws.triTree, ws.triLo, ws.triHi);
  computeNormalCones(x0, x1, tris, grain, false, ws);
  const BoxTree& tree = ws.triTree;
  std::vector<std::uint8_t>& flat = ws.flat;
  flat.resize(tree.nodes.size());
  for (std::size_t i = 0; i < flat.size(); ++i) flat[i] = ws.connected[i] && ws.coneAngle[i] < kFlatConeAngle;
  // The skipped self tests: flat nodes under no flat ancestor (children follow their parent).
  ws.culledNodes.clear();
  ws.cullParentFlat.assign(tree.nodes.size(), 0);
  for (std::size_t i = 0; i < tree.nodes.size(); ++i) {
    if (flat[i] && !ws.cullParentFlat[i]) ws.culledNodes.push_back(int(i));
    const bool below = flat[i] || ws.cullParentFlat[i];
    if (tree.nodes[i].left >= 0) ws.cullParentFlat[tree.nodes[i].left] = ws.cullParentFlat[tree.nodes[i].right] = below;
  }
  splitTraversal(tree, tree, true, ws, flat.data());
  gatherBlocks(ws.tasks.size(), 1, ws.blockPairs, ws.pairs, [&](std::size_t k, std::vector<Pair>& out) {
    const auto& task = ws.tasks[k];
    traverse(tree, task.a, tree, task.b, task.self, [&](int t1, int t2) {
      const auto& A = tris[std::size_t(t1)];
      const auto& B = tris[std::size_t(t2)];
      auto pointTriangle = [&](int owner, const std::array<int, 3>& T, int t) {
        for (int r = ws.repVertStart[std::size_t(owner)]; r < ws.repVertStart[std::size_t(owner) + 1]; ++r) {
          const int v = ws.repVert[std::size_t(r)];
          if (!shares(T, v) && boxesOverlap(ws.boxLo[std::size_t(v)], ws.boxHi[std::size_t(v)], ws.triLo[std::size_t(t)], ws.triHi[std::size_t(t)]))
            out.push_back({{v, T[0], T[1], T[2]}, false});
        }
      };
      pointTriangle(t1, B, t2);
      pointTriangle(t2, A, t1);
      for (int r = ws.repEdgeStart[std::size_t(t1)]; r < ws.repEdgeStart[std::size_t(t1) + 1]; ++r) {
        const std::size_t e = std::size_t(ws.repEdge[std::size_t(r)]);
        const auto& ea = edges[e];
        for (int q = ws.repEdgeStart[std::size_t(t2)]; q < ws.repEdgeStart[std::size_t(t2) + 1]; ++q) {
          const std::size_t f = std::size_t(ws.repEdge[std::size_t(q)]);
          const auto& eb = edges[f];
          if (ea[0] == eb[0] || ea[0] == eb[1] || ea[1] == eb[0] || ea[1] == eb[1]) continue;
          if (boxesOverlap(ws.edgeLo[e], ws.edgeHi[e], ws.edgeLo[f], ws.edgeHi[f]))
            out.push_back({{ea[0], ea[1], eb[0], eb[1]}, true});
        }
      }
    }, flat.data());
  });
  ws.candX1 = x1;
  ws.candPad = pad;
}

// Relative velocity of a contact along its normal and the inverse effective mass sum w_i^2 / m_i.
double normalVelocity(const std::array<int, 4>& v, const Impact& im, const std::vector<Vec3d>& vel) {
  Vec3d r = Vec3d::Zero();
  for (int i = 0; i < 4; ++i) r += im.w[i] * vel[v[i]];
  return r.dot(im.normal);
}
double inverseMass(const std::array<int, 4>& v, const Impact& im, const std::vector<double>& invMass) {
  double s = 0;
  for (int i = 0; i < 4; ++i) s += im.w[i] * im.w[i] * invMass[v[i]];
  return s;
}

// Whether the two groups of a pair (point | triangle, or edge | edge) can come within `gap` of each
// other: their boxes over the step (of the positions in x0 and x1, which hold the linear trajectories)
// grown by gap overlap. A cheap necessary test ahead of the exact ones, for candidates taken from a
// coarser broad phase (the proximity pass's boxes are grown by h / 2 more than the continuous one's).
bool groupsMayMeet(const std::array<int, 4>& v, bool edgeEdge, const std::vector<Vec3d>& x0,
                   const std::vector<Vec3d>& x1, double gap) {
  const int split = edgeEdge ? 2 : 1;
  Vec3d alo = x0[v[0]].cwiseMin(x1[v[0]]), ahi = x0[v[0]].cwiseMax(x1[v[0]]);
  Vec3d blo = x0[v[split]].cwiseMin(x1[v[split]]), bhi = x0[v[split]].cwiseMax(x1[v[split]]);
  for (int k = 1; k < 4; ++k) {
    if (k == split) continue;
    Vec3d& lo = k < split ? alo : blo;
    Vec3d& hi = k < split ? ahi : bhi;
    lo = lo.cwiseMin(x0[v[k]]).cwiseMin(x1[v[k]]);
    hi = hi.cwiseMax(x0[v[k]]).cwiseMax(x1[v[k]]);
  }
  return ((alo.array() - gap) <= bhi.array()).all() && ((ahi.array() + gap) >= blo.array()).all();
}

// All continuous collisions of the trajectories x -> x + dt v among the candidate pairs.
void detectCollisions(const std::vector<Vec3d>& x, const std::vector<Vec3d>& v,
                      const std::vector<std::array<int, 3>>& tris, const std::vector<std::array<int, 2>>& edges,
                      double dt, const ClothCollisionParams& p, ClothCollisionWorkspace& ws) {
  using Hit = ClothCollisionWorkspace::Hit;
  ws.x1.resize(x.size());
  ws.x1Frame.resize(x.size());
  double shift = 0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    ws.x1[i] = x[i] + dt * v[i];
    ws.x1Frame[i] = x[i] + dt * (v[i] - ws.frameVelocity);
    shift = std::max(shift, (ws.x1Frame[i] - ws.candX1[i]).cwiseAbs().maxCoeff());
  }
  // The candidates were found for end points candX1 with boxes grown by candPad. Boxes grown by tol
  // around the present end points lie inside those while no end point moved by more than
  // candPad - tol along any axis: the list is complete and one broad phase serves several passes.
  // Otherwise rebuild it, again with the slack of h / 2 for the passes to come.
  // The patches skipped as flat must still be flat for the new end points.
  if (!(shift <= ws.candPad - p.ccdTolerance) || !culledStillFlat(x, ws.x1Frame, tris, p.grain, ws))
    candidatePairs(x, ws.x1Frame, tris, edges, 0.5 * p.thickness + p.ccdTolerance, p.grain, ws);
  gatherBlocks(ws.pairs.size(), 256, ws.blockHits, ws.hits, [&](std::size_t i, std::vector<Hit>& out) {
    const auto& pr = ws.pairs[i];
    if (!groupsMayMeet(pr.v, pr.edgeEdge, x, ws.x1Frame, 2 * p.ccdTolerance)) return;
    const std::array<Vec3d, 4> a{x[pr.v[0]], x[pr.v[1]], x[pr.v[2]], x[pr.v[3]]};
    const std::array<Vec3d, 4> b{ws.x1[pr.v[0]], ws.x1[pr.v[1]], ws.x1[pr.v[2]], ws.x1[pr.v[3]]};
    const Impact im = pr.edgeEdge ? edgeEdgeImpact(a, b, p.ccdTolerance) : pointTriangleImpact(a, b, p.ccdTolerance);
    if (im.hit) out.push_back({pr.v, im});
  });
}

int findRoot(std::vector<int>& parent, int a) {
  while (parent[a] != a) {
    parent[a] = parent[parent[a]];
    a = parent[a];
  }
  return a;
}

// BFA02 section 7.4: each impact zone moves as a rigid body with the zone's linear and angular
// momentum. The motion x + dt (v_cm + w x r) is an affine map of the zone, so no two of its parts can
// cross one another during the step. A zone holding a pinned vertex does not move.
void rigidifyZones(const std::vector<Vec3d>& x, std::vector<Vec3d>& v, const std::vector<double>& invMass,
                   ClothCollisionWorkspace& ws, int& zones) {
  const std::size_t n = x.size();
  ws.zoneId.assign(n, -1);
  std::vector<int> roots;
  for (std::size_t i = 0; i < n; ++i)
    if (ws.inZone[i]) {
      const int r = findRoot(ws.zoneParent, int(i));
      if (ws.zoneId[r] < 0) {
        ws.zoneId[r] = int(roots.size());
        roots.push_back(r);
      }
    }
  zones = int(roots.size());
  struct Zone {
    double m = 0;
    Vec3d mx = Vec3d::Zero(), mv = Vec3d::Zero();
    bool pinned = false;
    Eigen::Matrix3d inertia = Eigen::Matrix3d::Zero();
    Vec3d L = Vec3d::Zero(), omega = Vec3d::Zero();
  };
  std::vector<Zone> z(roots.size());
  for (std::size_t i = 0; i < n; ++i) {
    if (!ws.inZone[i]) continue;
    Zone& q = z[ws.zoneId[findRoot(ws.zoneParent, int(i))]];
    if (invMass[i] == 0) { q.pinned = true; continue; }
    const double m = 1.0 / invMass[i];
    q.m += m;
    q.mx += m * x[i];
    q.mv += m * v[i];
  }
  for (Zone& q : z)
    if (q.m > 0) { q.mx /= q.m; q.mv /= q.m; }
  for (std::size_t i = 0; i < n; ++i) {
    if (!ws.inZone[i] || invMass[i] == 0) continue;
    Zone& q = z[ws.zoneId[findRoot(ws.zoneParent, int(i))]];
    const double m = 1.0 / invMass[i];
    const Vec3d r = x[i] - q.mx;
    q.L += m * r.cross(v[i] - q.mv);
    q.inertia += m * (r.squaredNorm() * Eigen::Matrix3d::Identity() - r * r.transpose());
  }
  for (Zone& q : z)
    if (q.m > 0) q.omega = q.inertia.completeOrthogonalDecomposition().solve(q.L);
  for (std::size_t i = 0; i < n; ++i) {
    if (!ws.inZone[i]) continue;
    const Zone& q = z[ws.zoneId[findRoot(ws.zoneParent, int(i))]];
    v[i] = q.pinned ? Vec3d::Zero() : Vec3d(q.mv + q.omega.cross(x[i] - q.mx));
  }
}

// A zone moves by x -> x + s dt (v_cm + omega x (x - x_cm)), an affine map A(s) = I + s dt [omega]x
// with det A = 1 + (s dt |omega|)^2 > 0: the signed volume of any four of its points keeps its sign
// over the step, so no point of a zone passes through one of its triangles, nor an edge through one
// of its edges (BFA02 7.4). A "hit" with all four vertices in one zone is a pair that started within
// the tolerance and stays there; counting it again would never let the zones converge.
void dropZoneInternalHits(ClothCollisionWorkspace& ws) {
  std::size_t keep = 0;
  for (std::size_t i = 0; i < ws.hits.size(); ++i) {
    const auto& v = ws.hits[i].v;
    bool internal = true;
    int r0 = -1;
    for (int k = 0; k < 4 && internal; ++k) {
      if (!ws.inZone[v[k]]) { internal = false; break; }
      const int r = findRoot(ws.zoneParent, v[k]);
      if (r0 < 0) r0 = r;
      internal = r == r0;
    }
    if (!internal) ws.hits[keep++] = ws.hits[i];
  }
  ws.hits.resize(keep);
}

// Coulomb friction of BFA02 section 7.2: the tangential relative velocity drops by mu times the
// normal change, never reversing.
Vec3d frictionChange(const Vec3d& vrel, const Vec3d& n, double dvn, double mu) {
  const Vec3d vt = vrel - vrel.dot(n) * n;
  const double vtn = vt.norm();
  if (vtn <= 0 || dvn <= 0 || mu <= 0) return Vec3d::Zero();
  return -std::min(mu * dvn / vtn, 1.0) * vt;
}

}  // namespace

ClothCollisionStats resolveClothCollisions(const std::vector<Vec3d>& x, std::vector<Vec3d>& v,
                                           const std::vector<double>& invMass,
                                           const std::vector<std::array<int, 3>>& tris,
                                           const std::vector<std::array<int, 2>>& edges,
                                           const std::vector<ShapeDef>& obstacles, double dt,
                                           const ClothCollisionParams& p, ClothCollisionWorkspace& ws) {
  ClothCollisionStats st;
  const std::size_t n = x.size();
  for (std::size_t i = 0; i < n; ++i)
    if (invMass[i] == 0) v[i] = Vec3d::Zero();

  // 1. Obstacles: where the end of the step lies within obstacleThickness of a surface, the normal
  //    velocity is raised so that it ends at that distance (first order in the signed distance), with
  //    friction on the tangential part. Each vertex alone: a parallel loop, no ordering issue.
  if (!obstacles.empty()) {
    st.obstacleContacts = int(deterministicReduce<long>(n, p.grain, 0L, [&](std::size_t b, std::size_t e) {
      long c = 0;
      for (std::size_t i = b; i < e; ++i) {
        if (invMass[i] == 0) continue;
        const Vec3d xe = x[i] + dt * v[i];
        const double phi = obstacleDistance(obstacles, xe);
        if (!(phi < p.obstacleThickness)) continue;
        const double eps = 1e-6;
        Vec3d g;
        for (int k = 0; k < 3; ++k) {
          Vec3d d = Vec3d::Zero();
          d[k] = eps;
          g[k] = obstacleDistance(obstacles, xe + d) - obstacleDistance(obstacles, xe - d);
        }
        if (g.squaredNorm() == 0) continue;
        const Vec3d nrm = g.normalized();
        const double dvn = (p.obstacleThickness - phi) / dt;
        v[i] += dvn * nrm + frictionChange(v[i], nrm, dvn, p.friction);
        ++c;
      }
      return c;
    }, [](long a, long b) { return a + b; }));
  }
  if (!p.selfCollision || tris.empty()) return st;

  // 2. Proximity (BFA02 7.2): pairs closer than h at the start of the step. An inelastic impulse stops
  //    their approach, then a spring impulse min(dt k d, m (0.1 d / dt - v_N)) pushes them apart,
  //    d = h - distance. Impulses are averaged per vertex (Jacobi) for stability. The candidates come
  //    from the boxes of the whole step grown by h / 2 + tol, so that the continuous passes can
  //    reuse them while no end point moved by more than h / 2 (see detectCollisions).
  //    The broad phase works in a frame moving with the cloth's mean velocity u: every test of the
  //    narrow phase depends only on the four points' relative positions at each time of the step,
  //    which a common motion x + s dt u leaves unchanged, while the swept boxes shrink from the
  //    cloth's whole motion to its motion relative to u (a falling sheet's boxes would otherwise
  //    overlap several rings of neighbours).
  Vec3d mv = Vec3d::Zero();
  double mass = 0;
  for (std::size_t i = 0; i < n; ++i)
    if (invMass[i] > 0) {
      mv += v[i] / invMass[i];
      mass += 1 / invMass[i];
    }
  ws.frameVelocity = mass > 0 ? Vec3d(mv / mass) : Vec3d::Zero();
  ws.x1Frame.resize(n);
  for (std::size_t i = 0; i < n; ++i) ws.x1Frame[i] = x[i] + dt * (v[i] - ws.frameVelocity);
  candidatePairs(x, ws.x1Frame, tris, edges, 0.5 * p.thickness + p.ccdTolerance, p.grain, ws);
  using Hit = ClothCollisionWorkspace::Hit;
  gatherBlocks(ws.pairs.size(), 256, ws.blockHits, ws.hits, [&](std::size_t i, std::vector<Hit>& out) {
    const auto& pr = ws.pairs[i];
    if (!groupsMayMeet(pr.v, pr.edgeEdge, x, x, p.thickness)) return;
    Impact im;
    Vec3d r;
    if (pr.edgeEdge) {
      const SegmentClosest c = closestSegmentSegment(x[pr.v[0]], x[pr.v[1]], x[pr.v[2]], x[pr.v[3]]);
      if (c.distance >= p.thickness) return;
      im.w = {1 - c.s, c.s, -(1 - c.t), -c.t};
      im.time = c.distance;
      r = (x[pr.v[0]] + c.s * (x[pr.v[1]] - x[pr.v[0]])) - (x[pr.v[2]] + c.t * (x[pr.v[3]] - x[pr.v[2]]));
      if (r.squaredNorm() < 1e-24) r = (x[pr.v[1]] - x[pr.v[0]]).cross(x[pr.v[3]] - x[pr.v[2]]);
    } else {
      const PointTriangleClosest c = closestPointTriangle(x[pr.v[0]], x[pr.v[1]], x[pr.v[2]], x[pr.v[3]]);
      if (c.distance >= p.thickness) return;
      im.w = {1, -c.bary[0], -c.bary[1], -c.bary[2]};
      im.time = c.distance;
      // Normal: the triangle's, on the point's side (BFA02 7.1).
      r = (x[pr.v[2]] - x[pr.v[1]]).cross(x[pr.v[3]] - x[pr.v[1]]);
      const Vec3d d = x[pr.v[0]] - (c.bary[0] * x[pr.v[1]] + c.bary[1] * x[pr.v[2]] + c.bary[2] * x[pr.v[3]]);
      if (r.dot(d) < 0) r = -r;
    }
    if (r.squaredNorm() == 0) return;
    im.normal = r.normalized();
    im.hit = true;
    out.push_back({pr.v, im});
  });
  ws.dv.assign(n, Vec3d::Zero());
  ws.dvCount.assign(n, 0);
  for (const Hit& h : ws.hits) {
    const Impact& im = h.impact;
    const double mInv = inverseMass(h.v, im, invMass);
    if (mInv <= 0) continue;
    Vec3d vrel = Vec3d::Zero();
    for (int k = 0; k < 4; ++k) vrel += im.w[k] * v[h.v[k]];
    const double vn = vrel.dot(im.normal);
    const double d = p.thickness - im.time;
    double dvn = vn < 0 ? -vn : 0.0;
    const double vsep = 0.1 * d / dt;
    if (vn + dvn < vsep) dvn += std::min(dt * p.repulsionStiffness * d * mInv, vsep - (vn + dvn));
    if (dvn <= 0) continue;
    ++st.proximityPairs;
    const Vec3d dvrel = dvn * im.normal + frictionChange(vrel, im.normal, dvn, p.friction);
    for (int k = 0; k < 4; ++k) {
      if (invMass[h.v[k]] == 0 || im.w[k] == 0) continue;
      ws.dv[h.v[k]] += (im.w[k] * invMass[h.v[k]] / mInv) * dvrel;
      ws.dvCount[h.v[k]]++;
    }
  }
  for (std::size_t i = 0; i < n; ++i)
    if (ws.dvCount[i] > 0) v[i] += ws.dv[i] / double(ws.dvCount[i]);

  // 3. Continuous collisions (BFA02 section 6): impulses pair by pair, in the detection order, so
  //    each colliding pair leaves with a small separating normal velocity. Then impact zones.
  ws.zoneParent.resize(n);
  std::iota(ws.zoneParent.begin(), ws.zoneParent.end(), 0);
  ws.inZone.assign(n, 0);
  const double target = 0.1 * p.ccdTolerance / dt;
  bool zones = false;
  for (int pass = 0; pass < p.impulseIterations + p.zoneIterations; ++pass) {
    detectCollisions(x, v, tris, edges, dt, p, ws);
    if (zones) dropZoneInternalHits(ws);
    ++st.ccdPasses;
    st.candidatePairs = int(ws.pairs.size());
    st.flatNodes = int(ws.culledNodes.size());
    if (pass == 0) st.collisions = int(ws.hits.size());
    if (ws.hits.empty()) return st;
    if (pass < p.impulseIterations) {
      for (const Hit& h : ws.hits) {
        const double mInv = inverseMass(h.v, h.impact, invMass);
        if (mInv <= 0) continue;
        const double vn = normalVelocity(h.v, h.impact, v);
        if (vn >= target) continue;
        const double J = (target - vn) / mInv;
        for (int k = 0; k < 4; ++k) v[h.v[k]] += (J * h.impact.w[k] * invMass[h.v[k]]) * h.impact.normal;
      }
      continue;
    }
    // Impact zones (BFA02 7.4): merge every colliding pair's vertices, make each zone rigid, repeat.
    // All four vertices join, a zero weight too: the pair's motion is the zone's only if all of its
    // vertices move with the zone (an edge whose far end stays out can still swing through).
    for (const Hit& h : ws.hits) {
      int r0 = -1;
      for (int k = 0; k < 4; ++k) {
        ws.inZone[h.v[k]] = 1;
        const int r = findRoot(ws.zoneParent, h.v[k]);
        if (r0 < 0) r0 = r;
        else if (r != r0) {
          // Smaller index becomes the root: a deterministic union.
          const int a = std::min(r, r0), b = std::max(r, r0);
          ws.zoneParent[b] = a;
          r0 = a;
        }
      }
    }
    rigidifyZones(x, v, invMass, ws, st.impactZones);
    zones = true;
  }
  // Zones did not converge within the budget: stopping every vertex keeps x, which is
  // intersection-free, so the fail-safe holds at the price of a lost step of motion.
  detectCollisions(x, v, tris, edges, dt, p, ws);
  if (zones) dropZoneInternalHits(ws);
  if (!ws.hits.empty()) {
    st.failsafeStop = true;
    std::fill(v.begin(), v.end(), Vec3d::Zero());
  }
  return st;
}

}  // namespace mb
