// Cloth collisions (Bridson, Fedkiw, Anderson 2002, "BFA02"): obstacles, proximity repulsion,
// continuous collision detection and impact zones. See collision.h for the order of the passes.
#include "engine/dynamics/collision.h"

#include <tbb/parallel_for.h>

#include <Eigen/Dense>
#include <algorithm>
#include <limits>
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

Impact pointTriangleImpact(const std::array<Vec3d, 4>& x0, const std::array<Vec3d, 4>& x1, double tol) {
  double ts[12];
  const int n = coplanarCandidates(x0, x1, tol, ts);
  for (int i = 0; i < n; ++i) {
    const double t = ts[i];
    const Vec3d p = lerp(x0[0], x1[0], t), a = lerp(x0[1], x1[1], t), b = lerp(x0[2], x1[2], t),
                c = lerp(x0[3], x1[3], t);
    const PointTriangleClosest cl = closestPointTriangle(p, a, b, c);
    if (cl.distance > tol) continue;
    Impact im;
    im.time = t;
    im.w = {1, -cl.bary[0], -cl.bary[1], -cl.bary[2]};
    Vec3d nrm = (b - a).cross(c - a);
    if (nrm.squaredNorm() == 0) nrm = p - (cl.bary[0] * a + cl.bary[1] * b + cl.bary[2] * c);
    if (nrm.squaredNorm() == 0) continue;
    im.normal = nrm.normalized();
    if (!orientApproaching(x0, x1, im)) continue;
    im.hit = true;
    return im;
  }
  return {};
}

Impact edgeEdgeImpact(const std::array<Vec3d, 4>& x0, const std::array<Vec3d, 4>& x1, double tol) {
  double ts[12];
  const int n = coplanarCandidates(x0, x1, tol, ts);
  for (int i = 0; i < n; ++i) {
    const double t = ts[i];
    const Vec3d a0 = lerp(x0[0], x1[0], t), a1 = lerp(x0[1], x1[1], t), b0 = lerp(x0[2], x1[2], t),
                b1 = lerp(x0[3], x1[3], t);
    const SegmentClosest cl = closestSegmentSegment(a0, a1, b0, b1);
    if (cl.distance > tol) continue;
    Impact im;
    im.time = t;
    im.w = {1 - cl.s, cl.s, -(1 - cl.t), -cl.t};
    Vec3d nrm = (a1 - a0).cross(b1 - b0);
    if (nrm.squaredNorm() <= 1e-20 * (a1 - a0).squaredNorm() * (b1 - b0).squaredNorm())
      nrm = (a0 + cl.s * (a1 - a0)) - (b0 + cl.t * (b1 - b0));  // parallel edges
    if (nrm.squaredNorm() == 0) continue;
    im.normal = nrm.normalized();
    if (!orientApproaching(x0, x1, im)) continue;
    im.hit = true;
    return im;
  }
  return {};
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
  tbb::parallel_for(std::size_t(0), nb, [&](std::size_t b) {
    std::vector<T>& o = blocks[b];
    o.clear();
    const std::size_t lo = b * grain, hi = std::min(n, lo + grain);
    for (std::size_t i = lo; i < hi; ++i) fn(i, o);
  });
  out.clear();
  for (std::size_t b = 0; b < nb; ++b) out.insert(out.end(), blocks[b].begin(), blocks[b].end());
}

bool shares(const std::array<int, 3>& t, int v) { return t[0] == v || t[1] == v || t[2] == v; }

// Candidate point-triangle and edge-edge pairs whose boxes over the step, x0 -> x1 and grown by
// `pad`, overlap (BFA02 section 6 broad phase). Adjacent primitives (sharing a vertex) are skipped.
void candidatePairs(const std::vector<Vec3d>& x0, const std::vector<Vec3d>& x1,
                    const std::vector<std::array<int, 3>>& tris, const std::vector<std::array<int, 2>>& edges,
                    double pad, double minCell, std::size_t grain, ClothCollisionWorkspace& ws) {
  using Pair = ClothCollisionWorkspace::Pair;
  const std::size_t nv = x0.size(), ne = edges.size();
  ws.boxLo.resize(nv);
  ws.boxHi.resize(nv);
  parallelBlocks(nv, grain, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {
      ws.boxLo[i] = x0[i].cwiseMin(x1[i]).array() - pad;
      ws.boxHi[i] = x0[i].cwiseMax(x1[i]).array() + pad;
    }
  });
  buildSpatialHash(ws.vertexHash, ws.boxLo, ws.boxHi, minCell);
  std::vector<Pair>& ptPairs = ws.ptPairs;
  gatherBlocks(tris.size(), grain, ws.blockPairs, ws.pairs, [&](std::size_t t, std::vector<Pair>& out) {
    const auto& tri = tris[t];
    Vec3d lo = ws.vertexHash.lo[tri[0]], hi = ws.vertexHash.hi[tri[0]];
    for (int k = 1; k < 3; ++k) {
      lo = lo.cwiseMin(ws.vertexHash.lo[tri[k]]);
      hi = hi.cwiseMax(ws.vertexHash.hi[tri[k]]);
    }
    querySpatialHash(ws.vertexHash, lo, hi, [&](int v) {
      if (!shares(tri, v)) out.push_back({{v, tri[0], tri[1], tri[2]}, false});
    });
  });
  ptPairs.swap(ws.pairs);
  // Edges: box of both endpoints' boxes.
  ws.boxLo.resize(ne);
  ws.boxHi.resize(ne);
  const std::vector<Vec3d>& vlo = ws.vertexHash.lo;
  const std::vector<Vec3d>& vhi = ws.vertexHash.hi;
  parallelBlocks(ne, grain, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {
      ws.boxLo[i] = vlo[edges[i][0]].cwiseMin(vlo[edges[i][1]]);
      ws.boxHi[i] = vhi[edges[i][0]].cwiseMax(vhi[edges[i][1]]);
    }
  });
  buildSpatialHash(ws.edgeHash, ws.boxLo, ws.boxHi, minCell);
  gatherBlocks(ne, grain, ws.blockPairs, ws.pairs, [&](std::size_t e, std::vector<Pair>& out) {
    const auto& ea = edges[e];
    querySpatialHash(ws.edgeHash, ws.edgeHash.lo[e], ws.edgeHash.hi[e], [&](int f) {
      if (std::size_t(f) <= e) return;
      const auto& eb = edges[f];
      if (ea[0] == eb[0] || ea[0] == eb[1] || ea[1] == eb[0] || ea[1] == eb[1]) return;
      out.push_back({{ea[0], ea[1], eb[0], eb[1]}, true});
    });
  });
  ptPairs.insert(ptPairs.end(), ws.pairs.begin(), ws.pairs.end());
  ws.pairs.swap(ptPairs);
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

// All continuous collisions of the trajectories x -> x + dt v among the candidate pairs.
void detectCollisions(const std::vector<Vec3d>& x, const std::vector<Vec3d>& v,
                      const std::vector<std::array<int, 3>>& tris, const std::vector<std::array<int, 2>>& edges,
                      double dt, double minCell, const ClothCollisionParams& p, ClothCollisionWorkspace& ws,
                      bool reusePairs) {
  using Hit = ClothCollisionWorkspace::Hit;
  ws.x1.resize(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) ws.x1[i] = x[i] + dt * v[i];
  if (!reusePairs) candidatePairs(x, ws.x1, tris, edges, p.ccdTolerance, minCell, p.grain, ws);
  gatherBlocks(ws.pairs.size(), 256, ws.blockHits, ws.hits, [&](std::size_t i, std::vector<Hit>& out) {
    const auto& pr = ws.pairs[i];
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

  double meanEdge = 0;
  for (const auto& e : edges) meanEdge += (x[e[0]] - x[e[1]]).norm();
  meanEdge = edges.empty() ? 1.0 : meanEdge / double(edges.size());
  // Cells of about two edge lengths: a query of an edge-sized box then visits at most 2 cells per axis.
  const double minCell = std::max(2 * meanEdge, 2 * p.thickness);

  // 2. Proximity (BFA02 7.2): pairs closer than h at the start of the step. An inelastic impulse stops
  //    their approach, then a spring impulse min(dt k d, m (0.1 d / dt - v_N)) pushes them apart,
  //    d = h - distance. Impulses are averaged per vertex (Jacobi) for stability. The candidates come
  //    from the boxes of the whole step grown by h / 2 + tol, so that the first continuous pass can
  //    reuse them when the repulsion moved no end point by more than h / 2.
  ws.x1.resize(n);
  for (std::size_t i = 0; i < n; ++i) ws.x1[i] = x[i] + dt * v[i];
  const double slack = 0.5 * p.thickness;
  candidatePairs(x, ws.x1, tris, edges, slack + p.ccdTolerance, minCell, p.grain, ws);
  using Hit = ClothCollisionWorkspace::Hit;
  gatherBlocks(ws.pairs.size(), 256, ws.blockHits, ws.hits, [&](std::size_t i, std::vector<Hit>& out) {
    const auto& pr = ws.pairs[i];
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
  double maxShift = 0;
  for (std::size_t i = 0; i < n; ++i)
    if (ws.dvCount[i] > 0) {
      const Vec3d d = ws.dv[i] / double(ws.dvCount[i]);
      v[i] += d;
      maxShift = std::max(maxShift, dt * d.norm());
    }
  // The new swept boxes grown by tol lie inside the old ones (grown by h/2 + tol) if no end point moved
  // by more than h/2: the candidate list is still complete for the first continuous pass.
  bool reusePairs = maxShift <= slack;

  // 3. Continuous collisions (BFA02 section 6): impulses pair by pair, in the detection order, so
  //    each colliding pair leaves with a small separating normal velocity. Then impact zones.
  ws.zoneParent.resize(n);
  std::iota(ws.zoneParent.begin(), ws.zoneParent.end(), 0);
  ws.inZone.assign(n, 0);
  const double target = 0.1 * p.ccdTolerance / dt;
  for (int pass = 0; pass < p.impulseIterations + p.zoneIterations; ++pass) {
    detectCollisions(x, v, tris, edges, dt, minCell, p, ws, reusePairs);
    reusePairs = false;
    ++st.ccdPasses;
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
    for (const Hit& h : ws.hits) {
      int r0 = -1;
      for (int k = 0; k < 4; ++k) {
        if (h.impact.w[k] == 0) continue;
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
  }
  // Zones did not converge within the budget: stopping every vertex keeps x, which is
  // intersection-free, so the fail-safe holds at the price of a lost step of motion.
  detectCollisions(x, v, tris, edges, dt, minCell, p, ws, false);
  if (!ws.hits.empty()) {
    st.failsafeStop = true;
    std::fill(v.begin(), v.end(), Vec3d::Zero());
  }
  return st;
}

}  // namespace mb
