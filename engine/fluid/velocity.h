#pragma once
/// \file
/// The node-based intermediate velocity of the paper's section VIII (after Guendelman, Selle, Losasso,
/// Fedkiw 2005): face velocities are averaged to the grid nodes, u* = advect(u^n) + dt f is computed at
/// the nodes (eq. 1), and only the change du = u* - u^n is averaged back and added to the faces. The
/// permanent velocity never goes through a face -> node -> face round trip, which would smear it.
/// Forces: buoyancy and vorticity confinement after Fedkiw, Stam, Jensen 2001 (eq. 8-11).
///
/// What the nodes cannot see: the faces hold r = u^n - A(N u^n) beyond the node field (N averages faces
/// to nodes, A nodes back to faces), e.g. a tangential (-1)^j mode, which N averages to zero and which is
/// divergence free, so the projection keeps it. Adding only A(du) leaves r frozen in place: never
/// advected with the flow, never damped. At a free surface that frozen face-level noise made one-cell
/// sheets outrun free fall and threw liquid into spray (dam breaks lost 6-17% of their volume over 2 s).
/// So r is carried by the flow with a semi-Lagrangian step of its own: u* = A(u* at the nodes) + SL(r).
/// Where the velocity is smooth r is O(dx^2) and this changes nothing; the hidden modes move with the
/// fluid and take the interpolation's damping, as they would under direct face advection.
#include "engine/fluid/advection.h"
#include "engine/grid/array3.h"
#include "engine/grid/grid.h"
#include "engine/solve/poisson.h"

namespace mb {

/// Body forces of the intermediate velocity. Everything optional; defaults add nothing.
struct VelocityForces {
  const Array3f* density = nullptr;      ///< cell-centred smoke/soot density (optional)
  const Array3f* temperature = nullptr;  ///< cell-centred temperature in K (optional)
  /// FSJ 2001 eq. 8: f_buoy = (-alpha rho + beta (T - T_amb)) up, with up = -gravity/|gravity|.
  /// T_amb is rounded to float first, so a temperature field filled with float(T_amb) gives exactly zero.
  double buoyancyAlpha = 0, buoyancyBeta = 0, ambientTemperature = 293.15;
  Vec3d gravity = Vec3d(0, -9.81, 0);    ///< gives the direction `up`; added as an acceleration only if applyGravity
  bool applyGravity = false;             ///< smoke is Boussinesq: gravity enters through buoyancy only
  /// FSJ 2001 eq. 9-11: f_conf = eps dx (N x omega), N = grad|omega| / |grad|omega||. 0 disables it.
  double vorticityEpsilon = 0;
};

/// Node-sized buffers of the node-based update, allocated once by resize() and reused every step.
struct NodeVelocityWorkspace {
  Array3f nu, nv, nw;  ///< u^n averaged to the nodes
  Array3f au, av, aw;  ///< u* at the nodes, then du = u* - u^n
  Array3f bu, bv, bw;  ///< MacCormack's second stage (allocated only when MacCormack is used)
  Array3f omega;       ///< |curl u^n| at the nodes (only when vorticity confinement is on)
  Array3f ru, rv, rw;  ///< face-shaped: r = u^n - A(N u^n), what the nodes cannot see
  Array3f su, sv, sw;  ///< face-shaped: r advected semi-Lagrangian over the step

  /// Allocates the node arrays for g (no-op when already sized).
  void resize(const GridShape& g, bool macCormack, bool vorticity);
};

/// Face -> node averaging: the x-velocity at node (i,j,k) is the mean of the x-faces (i, j-1..j, k-1..k)
/// that exist (4 inside, 2 on an edge of the domain, 1 on a corner line); likewise for v and w. On the
/// domain boundary the node therefore carries the velocity half a cell inside (zero-gradient extension):
/// harmless for u* because only the change du goes back to the faces, but node vorticity there is
/// one-sided and approximate.
void averageFacesToNodes(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w,
                         Array3f& nu, Array3f& nv, Array3f& nw);

/// Node -> face: x-face (i,j,k) += scale * mean of du at nodes (i, j..j+1, k..k+1), likewise for v and w.
/// Faces on a Wall side keep their value (their normal velocity is the wall's; the projection owns them).
void addNodeDeltaToFaces(const GridShape& g, const DomainBoundary& bc, const Array3f& du, const Array3f& dv,
                         const Array3f& dw, Array3f& u, Array3f& v, Array3f& w, float scale = 1.f);

/// Zeroes the faces the boundary conditions own: those on a Wall side, those next to a cell whose kind
/// (optional, CellKind per cell) is Solid, and those closed by a shell (optional weights, 0 = closed).
void zeroOwnedFaces(const GridShape& g, const DomainBoundary& bc, const Array3u8* kind, const FaceWeights* closed,
                    Array3f& fu, Array3f& fv, Array3f& fw);

/// The part of the face velocity the nodes cannot see: r = u - A(N u) with N u = (nu, nv, nw) from
/// averageFacesToNodes, and r = 0 on the faces zeroOwnedFaces names. r is resized to the face shapes.
void faceResidual(const GridShape& g, const DomainBoundary& bc, const Array3f& u, const Array3f& v,
                  const Array3f& w, const Array3f& nu, const Array3f& nv, const Array3f& nw, Array3f& ru,
                  Array3f& rv, Array3f& rw, const Array3u8* kind = nullptr, const FaceWeights* closed = nullptr);

/// Semi-Lagrangian (or MacCormack) self-advection of the node velocity: out(X) = n(X - dt n(X - dt/2 n(X))).
/// Traces through the node field itself (one trilinear stencil serves all three components). Departure
/// points are clamped into the domain box (the node box), i.e. zero-gradient extension at open sides.
/// MacCormack needs b* (node-sized) as scratch and limits each component to its stencil's min/max.
void advectNodeVelocity(const GridShape& g, double dt, AdvectionScheme scheme, const Array3f& nu,
                        const Array3f& nv, const Array3f& nw, Array3f& ou, Array3f& ov, Array3f& ow,
                        Array3f& bu, Array3f& bv, Array3f& bw);

/// Adds dt * (buoyancy + gravity if enabled) to the node velocities (fu, fv, fw). Density and temperature
/// at a node are the means of the up-to-8 cells around it.
void addBuoyancyAtNodes(const GridShape& g, double dt, const VelocityForces& f, Array3f& fu, Array3f& fv,
                        Array3f& fw);

/// |omega| at the nodes from central differences of the node velocity (one-sided on the domain boundary).
void nodeVorticityMagnitude(const GridShape& g, const Array3f& nu, const Array3f& nv, const Array3f& nw,
                            Array3f& omegaMag);

/// Adds dt * eps dx (N x omega) to (fu, fv, fw), with omega from (nu, nv, nw) and N from grad omegaMag
/// (FSJ 2001 eq. 9-11). Where |grad|omega|| is below 1% of |omega|/dx (|omega| constant to the resolution,
/// e.g. solid rotation or float noise) N is shortened toward zero instead of normalizing noise, so no
/// force and no NaN arise where N is undefined.
void addVorticityConfinementAtNodes(const GridShape& g, double dt, double epsilon, const Array3f& nu,
                                    const Array3f& nv, const Array3f& nw, const Array3f& omegaMag, Array3f& fu,
                                    Array3f& fv, Array3f& fw);

/// The whole intermediate velocity (paper section VIII): faces -> nodes, advect + forces at the nodes,
/// du back to the faces, and the faces' residual r advected semi-Lagrangian (see the file comment):
/// u* = u^n + A(du) + SL(r) - r. u, v, w are updated in place from u^n to u*. Faces next to Solid cells of
/// `solidCells` (the solids and obstacles the projection holds, optional) and faces `closedFaces` closes
/// (shells, optional) carry no residual: like wall faces, their velocity is the boundary's. No
/// allocation after the first call.
void intermediateVelocity(const GridShape& g, const DomainBoundary& bc, double dt, AdvectionScheme scheme,
                          const VelocityForces& forces, Array3f& u, Array3f& v, Array3f& w,
                          NodeVelocityWorkspace& ws, const Array3u8* solidCells = nullptr,
                          const FaceWeights* closedFaces = nullptr);

}  // namespace mb
