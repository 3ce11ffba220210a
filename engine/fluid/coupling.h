#pragma once
/// \file
/// The fluid's force on the solids (paper section VIII, after Guendelman, Selle, Losasso, Fedkiw 2005):
/// the coupling pressure of the variable-density Poisson equation
///   div (grad p / rho) = div u_old / dt
/// over the fluid and the moving solids' cells, each face's rho the fluid's or the solid's and u_old the
/// fluid's intermediate velocity u* or, in the solid, its velocity less the last coupling impulse; then
/// that pressure interpolated to each embedded surface triangle's barycentre, times its area and normal.
///
/// Discretely, with w_f = rho_ref / rho_f and unit spacing (engine/solve/poisson.h):
///   sum_f w_f (p_c - p_n) = -(rho_ref dx / dt) (sum of u_old over c's faces, outward, - S_c dx)
/// at every unknown cell c, S the divergence source (fire, fuel, volume control). p is in Pa.
///
/// Interpolation needs p beyond the unknowns (PressureSampler): on a wall the derivative
/// p_n = rho (u_old - u_wall) / dt along the wall's normal (the paper's ghost cells, with u_old the first
/// interior face's), so a body near a wall feels the same hydrostatic gradient as anywhere else; at an
/// open side 0; in air next to a liquid the ghost-fluid extension p_air = p_l (theta - 1) / theta, so the
/// pressure is linear down from the sub-cell surface, and 0 at any sampled point where the liquid's
/// level set says air; in a static obstacle the mean of its unknown neighbours; in the moving bodies'
/// cells the solve's own pressure (the paper's interpolation).
#include <array>
#include <functional>
#include <vector>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"
#include "engine/solve/mgpcg.h"
#include "engine/solve/poisson.h"

namespace mb {

/// What the coupling solve reads. `kind`: Fluid for every unknown (fluid and moving-solid cells), Solid for
/// static boundaries (obstacles, kinematic objects and solids that do not move), Air for a liquid's air.
/// u, v, w: u_old on the MAC faces. `liquidPhi` (optional): the free surface's ghost-fluid weights (the
/// caller gives moving-solid cells phi = 0, so a solid face to air is Dirichlet at the air cell's centre).
struct CouplingSolveInput {
  const GridShape* grid = nullptr;
  const Array3u8* kind = nullptr;
  DomainBoundary boundary{};
  const FaceWeights* weights = nullptr;
  const Array3f* u = nullptr;
  const Array3f* v = nullptr;
  const Array3f* w = nullptr;
  const Array3f* liquidPhi = nullptr;
  const Array3f* divergenceSource = nullptr;
  double dt = 0.0;
  double density = 1.0;  ///< rho_ref: the fluid's density (weights are rho_ref / rho_f)
  /// Rigid bodies eliminated into the solve (addRigidCouplingBodies), one term per body; optional.
  const std::vector<LowRankTerm>* rigid = nullptr;
  /// Moving sheets' nodes are among the terms (addShellCouplingNodes). Their terms join the two sides of
  /// the faces the sheet closes, so the V-cycle then averages those faces away on its coarse levels
  /// (MgpcgOptions::closedFaceTransfers off) instead of keeping the sides apart: Fig. 1 at the paper's
  /// grid, frame 34, took 11 coupling iterations so against 14 (the projection, which has no terms, 9
  /// against 15 with them on; 2026-12-25).
  bool sheetNodes = false;
};

/// A rigid body in the coupling solve the variational way (Batty, Bertails, Bridson 2007, "A fast
/// variational framework for accurate solid-fluid coupling"; beyond the paper, which solves the body as
/// a fluid of its density). The body keeps its six velocities: each face near it is shared between the
/// fluid, by the part of its control volume outside the body, and the body, by the part inside, and the
/// body's velocity after the solve, U = U_old + dt M^-1 F(p) with F the pressure's force and torque on
/// it, is eliminated into the pressure equation as the low-rank term rho_ref dx^3 J^T M^-1 J (the same J
/// gives the flux the body's motion pushes through each cell and the force that cell's pressure puts on
/// the body, so the operator stays symmetric). A body of the paper's kind is free to deform inside the
/// solve: a light one at the surface spreads over the water beside it, and its force is 5-12% short of
/// its weight at its draft; this one is rigid in the solve as it is in the dynamics.
struct RigidCouplingBody {
  Vec3d centre = Vec3d::Zero();  ///< world centre of mass: the torque's reference
  double mass = 0.0;             ///< kg
  Eigen::Matrix3d inertia = Eigen::Matrix3d::Identity();  ///< kg m^2, world axes, about the centre
  Vec3d velocity = Vec3d::Zero(), omega = Vec3d::Zero();  ///< u_old: the motion without the fluid's pressure
  Vec3d lo = Vec3d::Zero(), hi = Vec3d::Zero();            ///< world bounds of the body
  std::function<double(const Vec3d&)> distance;           ///< signed distance at a world point, < 0 inside
  /// The volume (m^3) the faces are to share with the body, the one its mass comes from, and its surface
  /// area (m^2); volume 0: as the distance has it. The distance and the surface the mass is computed from
  /// are two discretizations of the body and do not enclose the same volume (a melting ice cube's lattice
  /// level set held 0.7% more than its embedded surface at the start and 4% more after 0.8 s, and floated
  /// that much too high), so the distance is moved along its normal by (V_faces - volume) / area.
  double volume = 0.0, area = 0.0;
};

/// Puts rigid bodies into a coupling solve's arrays (a body's cells stay the fluid's: liquid or air by
/// the level set the caller gives them). Each face within dx of a body gets the fraction of its control
/// volume inside it, s = clamp(1/2 - phi / dx, 0, 1) with phi the body's distance at the face centre
/// (exact for a flat surface parallel to the face, and its sum over a column of faces is the body's
/// exact extent), after the volume matching of RigidCouplingBody::volume; a face two bodies reach goes to
/// the one with the larger s. The face's weight becomes
/// (1 - s) w and its u_old (1 - s) u_old + s (v + omega x r) . e_axis. Faces on a wall side and faces
/// next to a Solid cell keep theirs (the body moves no fluid through a wall). Fluid cells whose faces are
/// then all closed leave the unknowns (Solid). `terms` gets one LowRankTerm per body: per cell the sum
/// over its faces of s [n, r x n] (n the cell's outward normal, r from the centre of mass to the face),
/// C = rho_ref dx^3 M^-1.
void addRigidCouplingBodies(const GridShape& g, const DomainBoundary& boundary, double rhoRef,
                            const std::vector<RigidCouplingBody>& bodies, Array3u8& kind, FaceWeights& weights,
                            Array3f& u, Array3f& v, Array3f& w, std::vector<LowRankTerm>& terms);

/// The coupling pressure's force (N) and torque about the centre of mass (N m) on a body of
/// addRigidCouplingBodies: dx^2 sum over its cells of p J.
struct RigidWrench {
  Vec3d force = Vec3d::Zero(), torque = Vec3d::Zero();
};
RigidWrench rigidCouplingWrench(const GridShape& g, const LowRankTerm& term, const Array3f& pressure);

/// A MAC face a moving sheet closes, and the sheet's nodes that carry the crossing point: each with its
/// weight (the crossing's barycentric coordinate in the embedded triangle times the embedded vertex's
/// interpolation along its mesh edge), `count` of them.
struct ShellFaceHit {
  int axis = 0;
  std::size_t face = 0;  ///< linear index in the axis' face array
  int count = 0;
  std::array<std::uint32_t, 6> node{};
  std::array<double, 6> weight{};
};

/// Puts a moving sheet into a coupling solve the way addRigidCouplingBodies puts a rigid body: its node
/// velocities are eliminated into the pressure equation (two-way coupling of thin shells, Guendelman et
/// al. 2005 couple cloth through the faces it crosses). Every closed face's u_old becomes the sheet's
/// velocity at the crossing, sum w v_n . e_axis (v_n: `nodeVelocity`, u_old of the node); node n gets a
/// LowRankTerm, J = sum over its faces of w e_axis at the face's low cell and -w e_axis at its high cell
/// (the flux its motion pushes out of each), C = rho_ref dx^3 / m_n on its three velocities (the other
/// three columns zero). Nodes of zero mass (pinned) get none; their share of u_old is their velocity.
/// Faces next to a Solid cell are left out (a wall moves no air). `termNode[t]` is term t's node.
void addShellCouplingNodes(const GridShape& g, const Array3u8& kind, double rhoRef, const std::vector<ShellFaceHit>& hits,
                           const std::vector<double>& nodeMass, const std::vector<Vec3d>& nodeVelocity, Array3f& u,
                           Array3f& v, Array3f& w, std::vector<LowRankTerm>& terms, std::vector<std::uint32_t>& termNode);

/// Buffers of the coupling solve, reused across substeps.
struct CouplingWorkspace {
  MgpcgSolver solver;
  Array3d rhs, x;
};

/// Solves for the coupling pressure (Pa, 0 off the unknowns) into `pressure`. The solver is set up anew
/// every call (the solids move every substep). Throws std::runtime_error on a non-finite residual.
MgpcgStats solveCouplingPressure(const CouplingSolveInput& in, const MgpcgOptions& options, CouplingWorkspace& ws,
                                 Array3f& pressure);

/// The coupling pressure extended by one ring of ghost cells and to the non-unknown cells (see the file
/// comment), sampled trilinearly between cell centres.
class PressureSampler {
 public:
  /// `pressure` from solveCouplingPressure with the same input. `surfacePhi`: the level set sample() tells
  /// air by (default in.liquidPhi). The coupling passes the liquid's own, whose values inside the solids
  /// are the liquid or air beside them (liquid_in_solids), not the solve's, which is 0 in a moving body's
  /// cells: that read as air wherever a point's stencil was all body cells, and the underside of a ball
  /// resting on the floor felt no pressure at all (29 N up for its 28.7 N weight, 41 N of buoyancy).
  void build(const CouplingSolveInput& in, const Array3f& pressure, const Array3f* surfacePhi = nullptr);
  /// p at world point x (Pa); 0 where the surface level set (if any) is >= 0 at x, and outside the grid
  /// (no fluid there pushes).
  double sample(const Vec3d& x) const;
  /// grad p at the centre of unknown cell (i, j, k) (Pa/m), central differences with what the solve saw
  /// beside it: an Air neighbour at 0 (Dirichlet at its centre), a static Solid one at this cell's value
  /// (zero normal derivative), a wall's or open side's ghost as sample() has it.
  Vec3d gradientAtCell(const Array3u8& kind, int i, int j, int k) const;

 private:
  GridShape g_;
  int px_ = 0, py_ = 0, pz_ = 0;  // padded dims
  std::vector<double> p_;         // (nx+2)(ny+2)(nz+2), cell (i,j,k) at (i+1, j+1, k+1)
  const Array3f* surfacePhi_ = nullptr;  ///< sample()'s air test
  double at(int i, int j, int k) const {
    return p_[std::size_t(i + 1) + std::size_t(px_) * (std::size_t(j + 1) + std::size_t(py_) * std::size_t(k + 1))];
  }
};

/// The coupling pressure as the acceleration of a deformable solid's material: at each node (world
/// position), -grad p / rho_solid, with grad p trilinear between the centres of the solve's unknown cells
/// around the node (fluid and moving bodies; weights renormalized over those, 0 when there is none),
/// written to `accel` (3 per node). The dynamics applies it to every node's own mass, so the net force is
/// -int grad p dV over the body, the surface integral's (-oint p n dA) up to discretization, and a body of
/// the fluid's density in the fluid at rest takes exactly the acceleration that cancels gravity.
/// The surface form (the paper's, kept for rigid bodies) puts the force on the nodes of the elements the
/// surface cuts, whose masses follow the embedded volume down to a floor of 5% of the mean: in water,
/// where the pressure is a thousand times the air's, those nodes took kicks of tens of m/s in a substep
/// and a submerged elastic torus came apart within its first substeps.
void pressureAccelerations(const PressureSampler& p, const Array3u8& kind, const GridShape& g, double density,
                           const std::vector<Vec3f>& nodes, std::vector<double>& accel);

/// Pressure forces on a closed surface (outward counter-clockwise triangles, world positions): each
/// triangle's force -p(barycentre) area n, one third to each of its vertices, added to `vertexForce`
/// (resized to the vertex count, zeroed first). Returns the total force.
Vec3d surfacePressureForces(const PressureSampler& p, const std::vector<Vec3f>& vertices,
                            const std::vector<std::array<int, 3>>& triangles, std::vector<Vec3d>& vertexForce);

}  // namespace mb
