#pragma once
/// \file
/// Kinematic collision objects for solid dynamics (Losasso et al. 2006, section V: the ground, the
/// table and the obstacles the elastic and rigid solids hit). An object is a ShapeDef (its signed
/// distance comes from engine/levelset/shape.h, no new SDFs here) moved rigidly along a scripted path:
/// piecewise-linear keyframes of a translation. Solids query distance, outward normal and the object's
/// velocity at a world point; the object itself is never pushed.
#include <vector>

#include "engine/grid/grid.h"
#include "engine/levelset/shape.h"

namespace mb {

/// One keyframe of a scripted path: the shape is translated by `offset` at `time`.
struct KinematicKey {
  double time = 0.0;
  Vec3d offset = Vec3d::Zero();
};

/// A kinematic collision object: `shape` in its rest place, translated by the keyframed offset
/// (linear between keys, held before the first and after the last; no keys = static). Coulomb
/// friction coefficient `friction` is combined with the solid's as max(mu_solid, mu_object).
struct KinematicObject {
  ShapeDef shape;
  std::vector<KinematicKey> path;  ///< sorted by time
  double friction = 0.5;
};

/// Translation of the object at time t (keyframes interpolated linearly).
Vec3d kinematicOffset(const KinematicObject& o, double t);
/// Velocity of the object at time t (slope of the keyframe segment containing t; 0 outside).
Vec3d kinematicVelocity(const KinematicObject& o, double t);

/// The object's shape where it is at time t (the shape, CSG children included, translated by the path).
ShapeDef kinematicShapeAt(const KinematicObject& o, double t);

/// Signed distance (negative inside) of world point p to the object at time t.
double kinematicDistance(const KinematicObject& o, const Vec3d& p, double t);

/// What a solid point sees of the objects at time t: the smallest signed distance over all objects,
/// the outward unit normal there (central differences of that object's SDF, step h), the object's
/// velocity and friction. `object` is -1 when `objects` is empty. The normal (6 more SDF evaluations)
/// is computed only where phi < normalBand; elsewhere it is left +y (callers only need it in contact).
struct KinematicContact {
  double phi = 1e30;
  Vec3d normal = Vec3d::UnitY();
  Vec3d velocity = Vec3d::Zero();
  double friction = 0.0;
  int object = -1;
};
KinematicContact closestKinematic(const std::vector<KinematicObject>& objects, const Vec3d& p, double t,
                                  double h = 1e-4, double normalBand = 0.0);

/// A static ground plane y = height (normal +y), the most common object.
KinematicObject groundPlane(double height = 0.0, double friction = 0.5);

}  // namespace mb
