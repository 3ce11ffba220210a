#include "engine/dynamics/rigid.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include <Eigen/LU>

#include "engine/core/parallel.h"
#include "engine/grid/interpolate.h"

namespace mb {

using Eigen::Matrix3d;
using Eigen::Quaterniond;

namespace {

// Eberly, "Polyhedral Mass Properties (Revisited)": per-axis subexpressions of the face integrals.
inline void subexpressions(double w0, double w1, double w2, double& f1, double& f2, double& f3, double& g0,
                           double& g1, double& g2) {
  const double t0 = w0 + w1;
  f1 = t0 + w2;
  const double t1 = w0 * w0;
  const double t2 = t1 + w1 * t0;
  f2 = t2 + w2 * f1;
  f3 = w0 * t1 + w1 * t2 + w2 * f2;
  g0 = f2 + w0 * (f1 + w0);
  g1 = f2 + w1 * (f1 + w1);
  g2 = f2 + w2 * (f1 + w2);
}

template <class Point>
MassProperties massPropertiesImpl(const std::vector<Point>& vtx, const std::vector<std::array<int, 3>>& tris,
                                  double density) {
  // Integrals of 1, x, y, z, x^2, y^2, z^2, xy, yz, zx over the volume, each reduced by the divergence
  // theorem to a sum over the faces of polynomials in the corner coordinates (Mirtich 1996).
  double in[10] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
  for (const auto& t : tris) {
    const Vec3d p0 = vtx[std::size_t(t[0])].template cast<double>();
    const Vec3d p1 = vtx[std::size_t(t[1])].template cast<double>();
    const Vec3d p2 = vtx[std::size_t(t[2])].template cast<double>();
    const Vec3d d = (p1 - p0).cross(p2 - p0);
    double f1x, f2x, f3x, g0x, g1x, g2x, f1y, f2y, f3y, g0y, g1y, g2y, f1z, f2z, f3z, g0z, g1z, g2z;
    subexpressions(p0.x(), p1.x(), p2.x(), f1x, f2x, f3x, g0x, g1x, g2x);
    subexpressions(p0.y(), p1.y(), p2.y(), f1y, f2y, f3y, g0y, g1y, g2y);
    subexpressions(p0.z(), p1.z(), p2.z(), f1z, f2z, f3z, g0z, g1z, g2z);
    in[0] += d.x() * f1x;
    in[1] += d.x() * f2x;
    in[2] += d.y() * f2y;
    in[3] += d.z() * f2z;
    in[4] += d.x() * f3x;
    in[5] += d.y() * f3y;
    in[6] += d.z() * f3z;
    in[7] += d.x() * (p0.y() * g0x + p1.y() * g1x + p2.y() * g2x);
    in[8] += d.y() * (p0.z() * g0y + p1.z() * g1y + p2.z() * g2y);
    in[9] += d.z() * (p0.x() * g0z + p1.x() * g1z + p2.x() * g2z);
  }
  in[0] /= 6.0;
  for (int i = 1; i <= 3; ++i) in[i] /= 24.0;
  for (int i = 4; i <= 6; ++i) in[i] /= 60.0;
  for (int i = 7; i <= 9; ++i) in[i] /= 120.0;
  if (!(in[0] > 0.0))
    throw std::invalid_argument("surfaceMassProperties: enclosed volume not positive (open or inward surface)");
  MassProperties mp;
  mp.volume = in[0];
  mp.mass = density * in[0];
  const Vec3d c(in[1] / in[0], in[2] / in[0], in[3] / in[0]);
  mp.centre = c;
  const double V = in[0];
  // Second moments about the origin, shifted to the centre (parallel axis theorem).
  const double xx = in[4] - V * c.x() * c.x(), yy = in[5] - V * c.y() * c.y(), zz = in[6] - V * c.z() * c.z();
  const double xy = in[7] - V * c.x() * c.y(), yz = in[8] - V * c.y() * c.z(), zx = in[9] - V * c.z() * c.x();
  Matrix3d I;
  I << yy + zz, -xy, -zx,
       -xy, xx + zz, -yz,
       -zx, -yz, xx + yy;
  mp.inertia = density * I;
  return mp;
}

inline Matrix3d skew(const Vec3d& r) {
  Matrix3d S;
  S << 0, -r.z(), r.y(), r.z(), 0, -r.x(), -r.y(), r.x(), 0;
  return S;
}

Quaterniond integrateRotation(const Quaterniond& q, const Vec3d& omega, double dt) {
  const double w = omega.norm();
  if (w * dt < 1e-15) return q;
  Quaterniond r = Quaterniond(Eigen::AngleAxisd(w * dt, omega / w)) * q;
  r.normalize();
  return r;
}

struct Solver {
  RigidBodies& B;
  RigidWorkspace& ws;
  std::vector<double> invMass;

  Vec3d pointVelocity(int b, const Vec3d& r) const { return B.v[std::size_t(b)] + B.omega[std::size_t(b)].cross(r); }
  Vec3d relativeVelocity(const RigidContact& c) const {
    const Vec3d ua = pointVelocity(c.a, c.ra);
    const Vec3d ub = c.b >= 0 ? pointVelocity(c.b, c.rb) : c.vb;
    return ua - ub;
  }
  // K = sum over the moving bodies of (1/m) I - [r]x I^-1 [r]x: relative velocity change per impulse.
  void cacheImpulseMatrices(RigidContact& c) const {
    const Matrix3d Sa = skew(c.ra);
    c.ka = invMass[std::size_t(c.a)] * Matrix3d::Identity() - Sa * ws.invInertiaWorld[std::size_t(c.a)] * Sa;
    c.kb.setZero();
    if (c.b >= 0) {
      const Matrix3d Sb = skew(c.rb);
      c.kb = invMass[std::size_t(c.b)] * Matrix3d::Identity() - Sb * ws.invInertiaWorld[std::size_t(c.b)] * Sb;
    }
  }
  static Matrix3d impulseMatrix(const RigidContact& c, bool activeA, bool activeB) {
    Matrix3d K = Matrix3d::Zero();
    if (activeA) K += c.ka;
    if (activeB) K += c.kb;
    return K;
  }
  void apply(const RigidContact& c, const Vec3d& J, bool activeA, bool activeB) {
    if (activeA) {
      const std::size_t a = std::size_t(c.a);
      B.v[a] += invMass[a] * J;
      B.omega[a] += ws.invInertiaWorld[a] * c.ra.cross(J);
    }
    if (activeB && c.b >= 0) {
      const std::size_t b = std::size_t(c.b);
      B.v[b] -= invMass[b] * J;
      B.omega[b] -= ws.invInertiaWorld[b] * c.rb.cross(J);
    }
  }

  // Contacts at the predicted state (xPred, qPred): every surface vertex of a closer than `margin` to
  // (or inside) an object or another body. Arms use the current state; phi is the predicted distance.
  void detect(const std::vector<KinematicObject>& objects, double t1, const RigidParams& p, double margin) {
    const std::size_t n = B.count();
    ws.perBody.resize(n);
    parallelBlocks(n, p.grain, [&](std::size_t lo, std::size_t hi) {
      for (std::size_t a = lo; a < hi; ++a) {
        std::vector<RigidContact>& out = ws.perBody[a];
        out.clear();
        const Matrix3d Ra = ws.qPred[a].toRotationMatrix(), Rc = B.q[a].toRotationMatrix();
        for (int k = B.vertexStart[a]; k < B.vertexStart[a + 1]; ++k) {
          const Vec3d& pb = B.vertices[std::size_t(k)];
          const Vec3d pw = ws.xPred[a] + Ra * pb;
          const Vec3d ra = Rc * pb;
          if (!objects.empty()) {
            const KinematicContact kc = closestKinematic(objects, pw, t1, p.normalStep, margin);
            if (kc.phi < margin) {
              RigidContact c;
              c.a = int(a);
              c.ra = ra;
              c.n = kc.normal;
              c.vb = kc.velocity;
              c.phi = kc.phi;
              c.mu = std::max(B.friction[a], kc.friction);
              c.e = B.restitution[a];
              out.push_back(c);
            }
          }
          for (std::size_t b = 0; b < n; ++b) {
            if (b == a) continue;
            const double reach = B.boundRadius[a] + B.boundRadius[b];
            if ((ws.xPred[a] - ws.xPred[b]).squaredNorm() > reach * reach) continue;
            const Matrix3d Rb = ws.qPred[b].toRotationMatrix();
            const Vec3d local = Rb.transpose() * (pw - ws.xPred[b]) + B.sdfOffset[b];
            const double phi = rigidSdfDistance(B.sdf[b], local);
            if (phi >= margin) continue;
            RigidContact c;
            c.a = int(a);
            c.b = int(b);
            c.ra = ra;
            c.rb = (B.x[a] + ra) - B.x[b];
            c.n = Rb * rigidSdfNormal(B.sdf[b], local, p.normalStep);
            c.phi = phi;
            c.mu = std::max(B.friction[a], B.friction[b]);
            c.e = std::min(B.restitution[a], B.restitution[b]);
            out.push_back(c);
          }
        }
      }
    });
    ws.contacts.clear();
    for (const auto& l : ws.perBody) ws.contacts.insert(ws.contacts.end(), l.begin(), l.end());
    for (RigidContact& c : ws.contacts) cacheImpulseMatrices(c);
  }

  void predict(double dt, const Vec3d& extraVelocity) {
    const std::size_t n = B.count();
    ws.xPred.resize(n);
    ws.qPred.resize(n);
    for (std::size_t b = 0; b < n; ++b) {
      ws.xPred[b] = B.x[b] + dt * (B.v[b] + extraVelocity);
      ws.qPred[b] = integrateRotation(B.q[b], B.omega[b], dt);
    }
  }

  // One projected Gauss-Seidel update of a contact: normal impulse accumulated and clamped >= 0 so that
  // u_n reaches the target, then friction accumulated and clamped to the cone |jt| <= mu jn.
  void contactUpdate(RigidContact& c, double targetUn, bool activeA, bool activeB) {
    const Matrix3d K = impulseMatrix(c, activeA, activeB);
    Vec3d u = relativeVelocity(c);
    const double knn = c.n.dot(K * c.n);
    if (knn <= 0.0) return;
    const double jnNew = std::max(0.0, c.jn + (targetUn - u.dot(c.n)) / knn);
    apply(c, (jnNew - c.jn) * c.n, activeA, activeB);
    c.jn = jnNew;
    u = relativeVelocity(c);
    const Vec3d ut = u - u.dot(c.n) * c.n;
    const double utn = ut.norm();
    Vec3d jtNew = c.jt;
    if (utn > 1e-14) {
      const Vec3d t = ut / utn;
      const double ktt = t.dot(K * t);
      if (ktt > 0.0) jtNew -= (utn / ktt) * t;
    }
    const double limit = c.mu * c.jn;
    const double jtn = jtNew.norm();
    if (jtn > limit) jtNew *= limit / jtn;
    apply(c, jtNew - c.jt, activeA, activeB);
    c.jt = jtNew;
  }
};

}  // namespace

MassProperties surfaceMassProperties(const std::vector<Vec3d>& v, const std::vector<std::array<int, 3>>& t,
                                     double density) {
  return massPropertiesImpl(v, t, density);
}
MassProperties surfaceMassProperties(const std::vector<Vec3f>& v, const std::vector<std::array<int, 3>>& t,
                                     double density) {
  return massPropertiesImpl(v, t, density);
}

double rigidSdfDistance(const RigidSdf& s, const Vec3d& p) {
  if (s.analytic) return signedDistance(s.shape, p);
  return double(sampleCells(s.grid, s.phi, p));
}

Vec3d rigidSdfNormal(const RigidSdf& s, const Vec3d& p, double h) {
  // On a grid the difference step is at least half a cell, so the normal is not noise of the
  // trilinear kinks.
  const double step = s.analytic ? h : std::max(h, 0.5 * s.grid.dx);
  Vec3d g;
  for (int a = 0; a < 3; ++a) {
    Vec3d e = Vec3d::Zero();
    e[a] = step;
    g[a] = rigidSdfDistance(s, p + e) - rigidSdfDistance(s, p - e);
  }
  const double n = g.norm();
  return n > 0.0 ? Vec3d(g / n) : Vec3d::UnitY();
}

int addRigidBody(RigidBodies& B, const std::vector<Vec3d>& verts, const std::vector<std::array<int, 3>>& tris,
                 const RigidSdf& sdf, double density, double friction, double restitution,
                 const Quaterniond& frameRotation, const Vec3d& frameTranslation) {
  const MassProperties mp = surfaceMassProperties(verts, tris, density);
  const int id = int(B.count());
  B.mass.push_back(mp.mass);
  B.inertiaBody.push_back(mp.inertia);
  B.x.push_back(frameRotation * mp.centre + frameTranslation);
  B.q.push_back(frameRotation.normalized());
  B.v.push_back(Vec3d::Zero());
  B.omega.push_back(Vec3d::Zero());
  B.friction.push_back(friction);
  B.restitution.push_back(restitution);
  B.density.push_back(density);
  double r = 0.0;
  for (const Vec3d& p : verts) {
    B.vertices.push_back(p - mp.centre);
    r = std::max(r, (p - mp.centre).norm());
  }
  B.boundRadius.push_back(r);
  B.vertexStart.push_back(int(B.vertices.size()));
  B.triangles.insert(B.triangles.end(), tris.begin(), tris.end());
  B.triangleStart.push_back(int(B.triangles.size()));
  B.sdf.push_back(sdf);
  B.sdfOffset.push_back(mp.centre);
  return id;
}

void updateRigidSurface(RigidBodies& B, int b, const std::vector<Vec3d>& verts,
                        const std::vector<std::array<int, 3>>& tris) {
  const std::size_t i = std::size_t(b);
  const MassProperties mp = surfaceMassProperties(verts, tris, B.density[i]);
  const Vec3d shift = B.q[i] * mp.centre;  // new centre relative to the old one, world axes
  B.v[i] += B.omega[i].cross(shift);
  B.x[i] += shift;
  B.mass[i] = mp.mass;
  B.inertiaBody[i] = mp.inertia;
  B.sdfOffset[i] += mp.centre;
  // Splice the new surface into the flat arrays (later bodies' ranges shift).
  const int v0 = B.vertexStart[i], v1 = B.vertexStart[i + 1];
  const int t0 = B.triangleStart[i], t1 = B.triangleStart[i + 1];
  std::vector<Vec3d> nv;
  double r = 0.0;
  for (const Vec3d& p : verts) {
    nv.push_back(p - mp.centre);
    r = std::max(r, nv.back().norm());
  }
  B.vertices.erase(B.vertices.begin() + v0, B.vertices.begin() + v1);
  B.vertices.insert(B.vertices.begin() + v0, nv.begin(), nv.end());
  B.triangles.erase(B.triangles.begin() + t0, B.triangles.begin() + t1);
  B.triangles.insert(B.triangles.begin() + t0, tris.begin(), tris.end());
  const int dv = int(verts.size()) - (v1 - v0), dt = int(tris.size()) - (t1 - t0);
  for (std::size_t k = i + 1; k < B.vertexStart.size(); ++k) B.vertexStart[k] += dv;
  for (std::size_t k = i + 1; k < B.triangleStart.size(); ++k) B.triangleStart[k] += dt;
  B.boundRadius[i] = r;
}

Vec3d rigidWorldPoint(const RigidBodies& B, int b, const Vec3d& p) {
  return B.x[std::size_t(b)] + B.q[std::size_t(b)] * p;
}

RigidStepStats stepRigidBodies(RigidBodies& B, const RigidParams& p, const std::vector<KinematicObject>& objects,
                               double dt, RigidWorkspace& ws) {
  RigidStepStats stats;
  const std::size_t n = B.count();
  if (n == 0) return stats;
  Solver s{B, ws, {}};
  s.invMass.resize(n);
  ws.invInertiaWorld.resize(n);
  for (std::size_t b = 0; b < n; ++b) {
    s.invMass[b] = 1.0 / B.mass[b];
    const Matrix3d R = B.q[b].toRotationMatrix();
    ws.invInertiaWorld[b] = R * B.inertiaBody[b].inverse() * R.transpose();
  }
  const double t1 = p.time + dt;

  // (1) Collisions, at positions predicted with v + g dt; repeated because impulses change predictions
  // (Guendelman et al. 2003 sec. 7.1). The points of one detection act together: each approaching point
  // (faster than the restitution threshold; slower ones are resting contact, left to step 3) targets the
  // normal velocity -e u_n it arrived with, and their impulses are found by projected Gauss-Seidel with
  // Coulomb friction, as the contacts of step 3 are. One point after the other, each stopping only
  // itself, a box landing flat on a face turned about its first corner: with e = 0 it left the ground at
  // 0.5 m/s spinning at 15 rad/s (RigidCollision.ABoxLandingFlatStopsOrBouncesWithoutTurning).
  std::vector<double>& target = ws.target;
  for (int it = 0; it < p.collisionIterations; ++it) {
    s.predict(dt, dt * p.gravity);
    s.detect(objects, t1, p, 0.0);
    std::size_t hits = 0;
    for (const RigidContact& c : ws.contacts) {
      const double un = s.relativeVelocity(c).dot(c.n);
      if (-un <= p.restitutionThreshold) continue;
      target.resize(hits + 1);
      target[hits] = -c.e * un;
      ws.contacts[hits++] = c;
    }
    ws.contacts.resize(hits);
    stats.collisions += int(hits);
    if (hits == 0) break;
    for (int sweep = 0; sweep < p.contactIterations; ++sweep)
      for (std::size_t k = 0; k < hits; ++k) s.contactUpdate(ws.contacts[k], target[k], true, true);
  }

  // (2) Velocity update.
  for (std::size_t b = 0; b < n; ++b) B.v[b] += dt * p.gravity;

  // (3) Contact at positions predicted with the new velocities, for every vertex within contactMargin
  // of a surface. The target normal velocity lets a gap close exactly within the step (a speculative
  // contact: no impulse unless the step would end inside) and removes a fraction of an existing
  // penetration (phi now is estimated as the predicted distance minus dt u_n). The margin keeps the
  // contact set of a resting body the same from step to step, where vertices sit at phi ~ 0.
  s.predict(dt, Vec3d::Zero());
  s.detect(objects, t1, p, p.contactMargin);
  stats.contacts = int(ws.contacts.size());
  target.resize(ws.contacts.size());
  for (std::size_t k = 0; k < ws.contacts.size(); ++k) {
    const RigidContact& c = ws.contacts[k];
    const double phiNow = c.phi - dt * s.relativeVelocity(c).dot(c.n);
    target[k] = phiNow >= 0.0 ? -phiNow / dt : -p.penetrationRecovery * phiNow / dt;
  }
  for (int it = 0; it < p.contactIterations; ++it)
    for (std::size_t k = 0; k < ws.contacts.size(); ++k) s.contactUpdate(ws.contacts[k], target[k], true, true);

  // Shock propagation (Guendelman et al. 2003 sec. 7.2): bodies from the bottom up (along gravity);
  // a body's contacts with the ground and with bodies already visited are resolved with those as
  // infinitely massive, so support passes up the stack in one sweep.
  ws.order.resize(n);
  std::iota(ws.order.begin(), ws.order.end(), 0);
  const Vec3d up = p.gravity.squaredNorm() > 0.0 ? Vec3d(-p.gravity.normalized()) : Vec3d::UnitY();
  std::stable_sort(ws.order.begin(), ws.order.end(),
                   [&](int a, int b) { return B.x[std::size_t(a)].dot(up) < B.x[std::size_t(b)].dot(up); });
  ws.bodyContactStart.assign(n + 1, 0);
  for (const RigidContact& c : ws.contacts) {
    ++ws.bodyContactStart[std::size_t(c.a) + 1];
    if (c.b >= 0) ++ws.bodyContactStart[std::size_t(c.b) + 1];
  }
  for (std::size_t b = 0; b < n; ++b) ws.bodyContactStart[b + 1] += ws.bodyContactStart[b];
  ws.bodyContact.resize(std::size_t(ws.bodyContactStart[n]));
  {
    std::vector<int> fill(ws.bodyContactStart.begin(), ws.bodyContactStart.end() - 1);
    for (std::size_t k = 0; k < ws.contacts.size(); ++k) {
      const RigidContact& c = ws.contacts[k];
      ws.bodyContact[std::size_t(fill[std::size_t(c.a)]++)] = int(k);
      if (c.b >= 0) ws.bodyContact[std::size_t(fill[std::size_t(c.b)]++)] = int(k);
    }
  }
  std::vector<std::uint8_t>& done = ws.done;
  done.assign(n, 0);
  for (int b : ws.order) {
    for (int sweep = 0; sweep < p.shockIterations; ++sweep)
      for (int e = ws.bodyContactStart[std::size_t(b)]; e < ws.bodyContactStart[std::size_t(b) + 1]; ++e) {
        const std::size_t k = std::size_t(ws.bodyContact[std::size_t(e)]);
        RigidContact& c = ws.contacts[k];
        if (c.a == b && (c.b < 0 || done[std::size_t(c.b)])) s.contactUpdate(c, target[k], true, false);
        else if (c.b == b && done[std::size_t(c.a)]) s.contactUpdate(c, target[k], false, true);
      }
    done[std::size_t(b)] = 1;
  }

  // (4) Positions and orientations.
  for (std::size_t b = 0; b < n; ++b) {
    B.x[b] += dt * B.v[b];
    B.q[b] = integrateRotation(B.q[b], B.omega[b], dt);
  }
  return stats;
}

double rigidKineticEnergy(const RigidBodies& B) {
  double e = 0.0;
  for (std::size_t b = 0; b < B.count(); ++b) {
    const Matrix3d R = B.q[b].toRotationMatrix();
    const Matrix3d I = R * B.inertiaBody[b] * R.transpose();
    e += 0.5 * B.mass[b] * B.v[b].squaredNorm() + 0.5 * B.omega[b].dot(I * B.omega[b]);
  }
  return e;
}

}  // namespace mb
