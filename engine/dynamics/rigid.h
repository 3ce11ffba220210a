#pragma once
/// \file
/// Rigid bodies (Losasso et al. 2006, section V: ice cubes that stack, float and melt), after
/// Guendelman, Bridson, Fedkiw 2003, "Nonconvex rigid bodies with stacking":
///  - each body is a closed triangle surface (its embedded boundary) with mass, centre of mass and
///    inertia tensor integrated over the enclosed volume by the divergence theorem (Mirtich 1996;
///    Eberly, "Polyhedral mass properties"), recomputed when the surface changes (melting);
///  - collisions and contact are found by testing the surface vertices of one body against the signed
///    distance of the other (an analytic ShapeDef or a small grid level set, both in body space) or of a
///    kinematic object (kinematic.h);
///  - the step separates collision from contact (their section 7): (1) collisions with restitution,
///    found at the positions predicted with the current velocities plus gravity; (2) velocity update;
///    (3) inelastic contact with Coulomb friction at the positions predicted with the new velocities,
///    solved by sequential impulses with accumulated, clamped impulses (a projected Gauss-Seidel; Catto
///    2005) and then one shock-propagation sweep (their section 7.2) that processes bodies from the
///    bottom of the stack up, treating bodies already processed as infinitely massive; (4) positions
///    and orientations (quaternions) advance with the resolved velocities.
/// Deterministic: the serial solve visits contacts in a fixed order; detection runs in parallel per
/// body into per-body lists concatenated in body order.
#include <array>
#include <cstdint>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "engine/dynamics/kinematic.h"
#include "engine/grid/array3.h"
#include "engine/grid/grid.h"
#include "engine/levelset/shape.h"

namespace mb {

/// Mass, centre of mass, inertia about the centre (axes of the input frame) and volume of a uniform
/// solid bounded by a closed, outward-oriented triangle surface.
struct MassProperties {
  double mass = 0.0;
  double volume = 0.0;
  Vec3d centre = Vec3d::Zero();
  Eigen::Matrix3d inertia = Eigen::Matrix3d::Zero();
};

/// Divergence-theorem integrals of 1, x, x^2, xy over the enclosed volume (Eberly's formulation of
/// Mirtich 1996), times density. Throws std::invalid_argument if the enclosed volume is not positive
/// (open or inward-oriented surface).
MassProperties surfaceMassProperties(const std::vector<Vec3d>& vertices,
                                     const std::vector<std::array<int, 3>>& triangles, double density);
MassProperties surfaceMassProperties(const std::vector<Vec3f>& vertices,
                                     const std::vector<std::array<int, 3>>& triangles, double density);

/// The signed distance of a body in its own frame (the frame its surface was given in): an analytic
/// shape, or a cell-centred grid level set (trilinear, e.g. from io/mesh_to_levelset.h), negative
/// inside.
struct RigidSdf {
  bool analytic = true;
  ShapeDef shape;
  GridShape grid;
  Array3f phi;
};

/// Signed distance of a RigidSdf at a point of its frame, and its unit gradient (central differences
/// of step h).
double rigidSdfDistance(const RigidSdf& s, const Vec3d& p);
Vec3d rigidSdfNormal(const RigidSdf& s, const Vec3d& p, double h);

/// Rigid bodies as a structure of arrays. Body space has its origin at the centre of mass and the axes
/// of the frame the surface was given in; world p = x + R(q) p_body.
struct RigidBodies {
  std::vector<double> mass;
  std::vector<Eigen::Matrix3d> inertiaBody;  ///< about the centre of mass, body axes
  std::vector<Vec3d> x, v, omega;            ///< centre of mass, its velocity, angular velocity (world)
  std::vector<Eigen::Quaterniond> q;
  std::vector<double> friction, restitution, density;
  std::vector<double> boundRadius;           ///< max |vertex| in body space (broad phase)
  /// Surface of body b: vertices vertexStart[b] .. vertexStart[b+1) (body space) and triangles
  /// triangleStart[b] .. (indices local to the body).
  std::vector<int> vertexStart{0}, triangleStart{0};
  std::vector<Vec3d> vertices;
  std::vector<std::array<int, 3>> triangles;
  std::vector<RigidSdf> sdf;
  std::vector<Vec3d> sdfOffset;              ///< body space -> sdf frame: p_sdf = p_body + sdfOffset

  std::size_t count() const { return mass.size(); }
};

/// Adds a body from a closed surface given in some frame (its material frame), with the signed distance
/// `sdf` of the same frame. The body starts with its frame placed by `frameRotation` and
/// `frameTranslation` (world = frameRotation * p + frameTranslation), at rest. Returns its index.
int addRigidBody(RigidBodies& bodies, const std::vector<Vec3d>& surfaceVertices,
                 const std::vector<std::array<int, 3>>& triangles, const RigidSdf& sdf, double density,
                 double friction = 0.5, double restitution = 0.3,
                 const Eigen::Quaterniond& frameRotation = Eigen::Quaterniond::Identity(),
                 const Vec3d& frameTranslation = Vec3d::Zero());

/// Replaces body b's surface (melting) by one given in the body's current body space; mass properties
/// are recomputed with the body's density, x moves to the new centre of mass and v takes the velocity
/// of that point (omega unchanged), so that the material keeps its motion.
void updateRigidSurface(RigidBodies& bodies, int b, const std::vector<Vec3d>& bodySpaceVertices,
                        const std::vector<std::array<int, 3>>& triangles);

/// World position of body b's body-space point p.
Vec3d rigidWorldPoint(const RigidBodies& bodies, int b, const Vec3d& p);

struct RigidParams {
  Vec3d gravity = Vec3d(0.0, -9.81, 0.0);
  int collisionIterations = 5;
  int contactIterations = 30;
  int shockIterations = 20;     ///< Gauss-Seidel sweeps per body in the shock-propagation pass
  /// Fraction of an existing penetration removed per step by the contact target velocity.
  double penetrationRecovery = 0.2;
  /// Approach speeds (m/s) at or below this are not collisions: no restitution, left to contact.
  double restitutionThreshold = 0.2;
  /// Vertices closer than this (m) to a surface at the predicted positions become speculative contacts.
  double contactMargin = 2e-3;
  double time = 0.0;            ///< time at the start of the step (kinematic paths)
  double normalStep = 1e-4;     ///< finite-difference step of SDF normals (m)
  std::size_t grain = 1;        ///< bodies per detection task (0 = serial, same result)
};

struct RigidStepStats {
  int collisions = 0;           ///< approaching points of the collision passes, summed over the passes
  int contacts = 0;             ///< contact points in the contact pass
};

/// One contact point (internal to the solver, public so that the workspace can hold them).
struct RigidContact {
  int a = -1, b = -1;           ///< b = -1: kinematic object
  Vec3d ra = Vec3d::Zero(), rb = Vec3d::Zero();  ///< arms from the centres of mass (world)
  Vec3d n = Vec3d::UnitY();     ///< normal out of b (or the object), pointing towards a
  Vec3d vb = Vec3d::Zero();     ///< kinematic object velocity
  double phi = 0.0;             ///< current signed distance estimate (negative = penetrating)
  double mu = 0.0, e = 0.0;
  double jn = 0.0;              ///< accumulated normal impulse
  Vec3d jt = Vec3d::Zero();     ///< accumulated tangential impulse
  /// Each body's part of the impulse matrix, (1/m) I - [r]x I^-1 [r]x (zero for a kinematic b).
  Eigen::Matrix3d ka = Eigen::Matrix3d::Zero(), kb = Eigen::Matrix3d::Zero();
};

struct RigidWorkspace {
  std::vector<std::vector<RigidContact>> perBody;
  std::vector<RigidContact> contacts;
  std::vector<Vec3d> xPred;
  std::vector<Eigen::Quaterniond> qPred;
  std::vector<Eigen::Matrix3d> invInertiaWorld;
  std::vector<int> order;
  std::vector<int> bodyContactStart, bodyContact;  ///< contacts of each body (shock propagation)
  std::vector<double> target;                      ///< target normal velocity per contact
  std::vector<std::uint8_t> done;
};

/// One step of dt of all bodies against each other and the kinematic objects.
RigidStepStats stepRigidBodies(RigidBodies& bodies, const RigidParams& params,
                               const std::vector<KinematicObject>& objects, double dt, RigidWorkspace& ws);

/// Kinetic energy (translational + rotational) of all bodies.
double rigidKineticEnergy(const RigidBodies& bodies);

}  // namespace mb
