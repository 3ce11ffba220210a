#include "engine/dynamics/kinematic.h"

#include <algorithm>

namespace mb {

namespace {
// Index of the segment [path[s], path[s+1]] containing t, or -1 before / -2 after / -3 no segment.
int segmentOf(const std::vector<KinematicKey>& path, double t) {
  if (path.size() < 2) return -3;
  if (t < path.front().time) return -1;
  if (t >= path.back().time) return -2;
  const auto it = std::upper_bound(path.begin(), path.end(), t,
                                   [](double v, const KinematicKey& k) { return v < k.time; });
  return int(it - path.begin()) - 1;
}
}  // namespace

Vec3d kinematicOffset(const KinematicObject& o, double t) {
  if (o.path.empty()) return Vec3d::Zero();
  const int s = segmentOf(o.path, t);
  if (s == -3 || s == -1) return o.path.front().offset;
  if (s == -2) return o.path.back().offset;
  const KinematicKey& a = o.path[std::size_t(s)];
  const KinematicKey& b = o.path[std::size_t(s) + 1];
  const double span = b.time - a.time;
  const double w = span > 0.0 ? (t - a.time) / span : 1.0;
  return (1.0 - w) * a.offset + w * b.offset;
}

Vec3d kinematicVelocity(const KinematicObject& o, double t) {
  const int s = segmentOf(o.path, t);
  if (s < 0) return Vec3d::Zero();
  const KinematicKey& a = o.path[std::size_t(s)];
  const KinematicKey& b = o.path[std::size_t(s) + 1];
  const double span = b.time - a.time;
  return span > 0.0 ? Vec3d((b.offset - a.offset) / span) : Vec3d::Zero();
}

namespace {
void translateShape(ShapeDef& s, const Vec3d& d) {
  s.center += d;
  for (ShapeDef& c : s.children) translateShape(c, d);
}
}  // namespace

ShapeDef kinematicShapeAt(const KinematicObject& o, double t) {
  ShapeDef s = o.shape;
  translateShape(s, kinematicOffset(o, t));
  return s;
}

double kinematicDistance(const KinematicObject& o, const Vec3d& p, double t) {
  return signedDistance(o.shape, p - kinematicOffset(o, t));
}

KinematicContact closestKinematic(const std::vector<KinematicObject>& objects, const Vec3d& p, double t,
                                  double h, double normalBand) {
  KinematicContact c;
  Vec3d q = p;
  for (std::size_t i = 0; i < objects.size(); ++i) {
    const Vec3d qi = p - kinematicOffset(objects[i], t);
    const double d = signedDistance(objects[i].shape, qi);
    if (d >= c.phi) continue;
    c.phi = d;
    c.object = int(i);
    q = qi;
  }
  if (c.object < 0 || c.phi >= normalBand) return c;
  const KinematicObject& o = objects[std::size_t(c.object)];
  // The normal is the SDF gradient; central differences work for every shape kind including CSG
  // (where the gradient is that of the active primitive).
  Vec3d g;
  for (int a = 0; a < 3; ++a) {
    Vec3d e = Vec3d::Zero();
    e[a] = h;
    g[a] = (signedDistance(o.shape, q + e) - signedDistance(o.shape, q - e)) / (2.0 * h);
  }
  const double n = g.norm();
  c.normal = n > 1e-12 ? Vec3d(g / n) : Vec3d::UnitY();
  c.velocity = kinematicVelocity(o, t);
  c.friction = o.friction;
  return c;
}

KinematicObject groundPlane(double height, double friction) {
  KinematicObject o;
  o.shape.kind = ShapeKind::Plane;
  o.shape.center = Vec3d(0.0, height, 0.0);
  o.shape.axis = Vec3d::UnitY();
  o.friction = friction;
  return o;
}

}  // namespace mb
