#pragma once
/// \file
/// Prescribed velocity fields of the level-set validation cases, filled on MAC faces at time t:
///  - rigid rotation (Zalesak's slotted disk as a thin slab, the slotted sphere: Zalesak 1979, Enright,
///    Fedkiw, Ferziger, Mitchell 2002 sections 5.1 and 5.3),
///  - the 2D single vortex with period T (Bell, Colella, Glaz 1989; LeVeque 1996; Enright et al. 5.2),
///  - the 3D deformation field of LeVeque 1996 with period T = 3 (Enright et al. 2002 section 5.4).
/// The single vortex and the deformation field are written on the unit cube; here that cube is the box
/// [origin, origin + L]^3 of the grid with L = nx dx (world velocity = L x unit velocity, so the period
/// in seconds is the same). Their face values come from a stream function / vector potential sampled on
/// the grid edges and differenced (a discrete curl), so the MAC field is discretely divergence free up
/// to float rounding: the discrete divergence of a discrete curl vanishes identically. For the single
/// vortex the differenced stream function is the exact face average of the velocity; for the
/// deformation field it is the face average to second order (midpoint rule on the edges).
#include "engine/grid/array3.h"
#include "engine/grid/grid.h"

namespace mb {

/// Exact rigid rotation u = omega x (x - centre) at a world point (omega in rad/s along the axis).
Vec3d rigidRotationVelocity(const Vec3d& centre, const Vec3d& omega, const Vec3d& x);

/// Fills the MAC faces of g (u: nx+1 x ny x nz, v, w likewise; resized) with the rigid rotation sampled
/// at the face centres. Every component is independent of its own coordinate, so the point samples are
/// discretely divergence free (to float rounding) for any axis.
void fillRigidRotation(const GridShape& g, const Vec3d& centre, const Vec3d& omega, Array3f& u, Array3f& v,
                       Array3f& w);

/// The single vortex on the unit square at unit coordinates q in [0,1]^2 (z ignored), time t, period T:
/// u = -sin^2(pi x) sin(2 pi y) cos(pi t / T), v = sin^2(pi y) sin(2 pi x) cos(pi t / T), w = 0 (unit
/// velocity; stream function psi = sin^2(pi x) sin^2(pi y) cos(pi t / T) / pi, u = -psi_y, v = psi_x).
/// The flow reverses at t = T/2 and brings the interface back at t = T.
Vec3d singleVortexVelocity(const Vec3d& q, double t, double period);

/// Fills the MAC faces with the single vortex in the xy planes (w = 0) on the grid's unit box, from
/// differences of psi at the z-edges: the exact face averages, discretely divergence free.
void fillSingleVortex(const GridShape& g, double t, double period, Array3f& u, Array3f& v, Array3f& w);

/// LeVeque's 3D deformation field at unit coordinates q in [0,1]^3 (unit velocity):
/// u = 2 sin^2(pi x) sin(2 pi y) sin(2 pi z) c, v = -sin(2 pi x) sin^2(pi y) sin(2 pi z) c,
/// w = -sin(2 pi x) sin(2 pi y) sin^2(pi z) c, c = cos(pi t / T). It is the curl of the vector potential
/// A = (0, -sin^2(pi x) sin(2 pi y) sin^2(pi z), sin^2(pi x) sin^2(pi y) sin(2 pi z)) c / pi.
Vec3d deformationVelocity(const Vec3d& q, double t, double period);

/// Fills the MAC faces with the deformation field on the grid's unit box, from the discrete curl of A
/// sampled at the y- and z-edge centres: discretely divergence free, face averages to O(dx^2).
void fillDeformation(const GridShape& g, double t, double period, Array3f& u, Array3f& v, Array3f& w);

/// Largest |discrete divergence| (1/s) of a MAC field over the cells of g: the sum over axes of the face
/// differences divided by dx.
double maxMacDivergence(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w);

}  // namespace mb
