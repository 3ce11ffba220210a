#pragma once
/// \file
/// Thin shells (the paper's burning paper and draped cloth, Losasso et al. 2006 section III and
/// Figs. 1, 12, 14): a triangle membrane with corotated linear elasticity (plane stress, Young's
/// modulus times thickness) and dihedral-angle bending (the energy of Grinspun et al. 2003, "Discrete
/// shells", whose gradient is the bending force direction of Bridson, Marino, Fedkiw 2003), integrated
/// by linearised backward Euler with preconditioned CG (Baraff and Witkin 1998), pinned vertices held
/// by filtering the solve, then collisions (collision.h: obstacles given by ShapeDef signed distances,
/// proximity repulsion, continuous self-collision, impact zones).
#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include <Eigen/Core>

#include "engine/dynamics/collision.h"
#include "engine/grid/grid.h"
#include "engine/levelset/shape.h"
#include "engine/mesh/tri_mesh.h"
#include "engine/solve/cholmod_solver.h"

namespace mb {

struct ClothParams {
  Vec3d gravity = Vec3d(0, -9.81, 0);
  double stretchStiffness = 1000;  ///< Young's modulus times thickness, N/m (membrane, plane stress)
  double poissonRatio = 0.3;
  double bendingStiffness = 1e-4;  ///< N m (E t^3 / (12 (1 - nu^2)) for a plate)
  double massDamping = 0;          ///< alpha, 1/s: damping force -alpha m v
  double stiffnessDamping = 0;     ///< beta, s: damping force -beta H v (Rayleigh)
  double cgTolerance = 1e-5;       ///< relative residual of the backward Euler solve
  int cgMaxIterations = 200;
  ClothCollisionParams collision;
  std::size_t grain = 1024;  ///< block size of the parallel loops (fixed: deterministic)
};

/// A sheet as plain arrays. Rest data: per triangle the area and the gradients g_a of the barycentric
/// coordinates in the rest plane (F = sum_a x_a g_a^T), per interior edge the rest dihedral angle and
/// the weight 3 |e|^2 / (A1 + A2) of Grinspun et al. 2003.
struct ClothBody {
  std::vector<Vec3d> x, v;
  std::vector<double> mass;
  std::vector<std::uint8_t> pinned;  ///< 1: held at its position, velocity zero
  std::vector<std::array<int, 3>> tris;
  std::vector<double> restArea;
  std::vector<std::array<Vec2d, 3>> restGrad;
  /// (e0, e1, a, b): the shared edge e0-e1, a opposite it in one triangle and b in the other.
  std::vector<std::array<int, 4>> bendingEdges;
  std::vector<double> bendRestAngle, bendWeight;
  std::vector<std::array<int, 2>> edges;  ///< unique edges, for edge-edge collisions

  std::size_t vertexCount() const { return x.size(); }
};

/// Builds a body at rest (v = 0) from rest positions and triangles; lumped mass density * area / 3
/// per vertex (kg/m^2). Rest dihedral angles come from the rest positions (0 for a flat sheet).
ClothBody makeClothBody(const std::vector<Vec3d>& rest, const std::vector<std::array<int, 3>>& tris,
                        double density);

/// The engine's shell mesh mapped into the world as systems/shell.cpp maps it:
/// world = center + u_axis * m.x + v_axis * m.y for the material position m of each node.
ClothBody makeClothFromShell(const TriMesh& mesh, const Vec3d& center, const Vec3d& uAxis, const Vec3d& vAxis,
                             double density);

/// Pins every vertex within `radius` of `point` (world); returns how many.
int pinVerticesNear(ClothBody& body, const Vec3d& point, double radius);

/// Signed dihedral angle at edge e0-e1 between triangles (e0, e1, a) and (e1, e0, b): 0 when flat,
/// and its gradient with respect to (e0, e1, a, b).
double dihedralAngle(const Vec3d& e0, const Vec3d& e1, const Vec3d& a, const Vec3d& b,
                     std::array<Vec3d, 4>* grad = nullptr);

struct ClothEnergy {
  double kinetic = 0, membrane = 0, bending = 0, gravity = 0;
  double total() const { return kinetic + membrane + bending + gravity; }
};
/// Energies of the body (gravity potential -m g . x, zero at the origin).
ClothEnergy clothEnergy(const ClothBody& body, const ClothParams& params);

/// Elastic plus bending forces (minus the gradient of membrane + bending energy), no gravity.
void clothElasticForces(const ClothBody& body, const ClothParams& params, std::vector<Vec3d>& force);

/// Reused scratch: the block sparse pattern of the stiffness (3x3 blocks by vertex pair, built once per
/// topology), per-element scratch, CG vectors and the collision workspace.
struct ClothWorkspace {
  std::size_t vertices = 0, triangles = 0, bends = 0;
  std::vector<std::array<int, 3>> patternTris;   ///< the triangles the pattern was built for
  std::vector<int> rowStart, col;                 ///< block CSR of the vertex adjacency
  std::vector<int> contribStart;                  ///< per block: its element contributions
  std::vector<std::int64_t> contrib;              ///< (element * 16 + a * 4 + b) * 2 + (1 for bending)
  std::vector<int> vtStart, vtElem;               ///< vertex -> (triangle * 3 + local)
  std::vector<int> vbStart, vbElem;               ///< vertex -> (bend * 4 + local)
  /// The blocks of the step's system matrix (mass + dt^2 stiffness, pinned rows and columns zero) that
  /// CG multiplies, in single precision: the matrix product streams them ~85 times a step and is bound
  /// by memory bandwidth, and their rounding (6e-8 relative) is far below the solve's tolerance.
  /// Block k is the 3x3 column-major single-precision matrix at A[9 k] (three floats of slack at the
  /// end, so the product may load each column as four floats).
  std::vector<float> A;
  std::vector<Eigen::Vector4f> pf;  ///< the CG direction in single precision, padded, for the product
  std::vector<std::array<Vec3d, 3>> triForce;      ///< per triangle: forces on its vertices
  std::vector<Eigen::Matrix<double, 3, 2>> triR;    ///< per triangle: rotation of F = R S
  std::vector<Eigen::Matrix2d> triS2;               ///< per triangle: clamped 2nd Piola-Kirchhoff stress
  std::vector<std::array<Vec3d, 4>> bendForce;
  /// Per bending element: sqrt(c) grad theta at its four vertices, whose outer products are its
  /// Gauss-Newton stiffness blocks (single precision: half the memory the assembly streams; bending is
  /// orders of magnitude softer than the membrane, so the rounding is invisible in H v).
  std::vector<std::array<Eigen::Vector3f, 4>> bendRoot;
  std::vector<int> transposeOf;  ///< per block (i, j): the index of block (j, i)
  std::vector<Vec3d> HvUpper;    ///< per block (i, j) above the diagonal: H_ij^T v_i, for row j's H v
  std::vector<Vec3d> force, rhs, dv, r, z, p, Ap, tmp;
  std::vector<Eigen::Matrix3f> precond;  ///< block-Jacobi inverses of the diagonal blocks
  std::vector<double> invMass;
  /// Multilevel preconditioner (cloth.cpp): vertex aggregates and aggregates of those, built once per
  /// topology and set of pins, and the Galerkin coarse matrix P^T A P of the second factored every step.
  std::vector<std::uint8_t> aggPinned;             ///< the pins the aggregates were built for
  std::vector<int> aggOf;                          ///< aggregate of each vertex (-1: pinned)
  std::vector<int> aggStart, aggMember;            ///< vertices of each aggregate
  /// The first level's aggregates, whose 3x3 Galerkin diagonal blocks act as a middle level.
  std::vector<int> midOf, midStart, midMember, midUp;  ///< midUp: the coarse aggregate holding each
  std::vector<Eigen::Matrix3d> midInverse;
  std::vector<Vec3d> midSum;
  std::vector<int> coarseStart, coarseFine;        ///< per coarse lower block: the fine blocks summed in it
  std::vector<std::array<int, 2>> coarseBlock;     ///< (row, column) aggregate of each coarse lower block
  std::vector<SparseEntry> coarseEntries;
  std::vector<double> coarseRhs, coarseSol;
  std::unique_ptr<CholmodSolver> coarse;
  ClothCollisionWorkspace collision;
};

struct ClothStepStats {
  int cgIterations = 0;
  double cgResidual = 0;  ///< relative
  ClothCollisionStats collision;
  /// Wall seconds of the phases: element forces and the assembly of the linear system, the CG solve,
  /// the collision passes (obstacles, proximity, continuous, zones).
  double assemblySeconds = 0, solveSeconds = 0, collisionSeconds = 0;
};

/// Makes `ws` fit `body`'s topology, as stepCloth does first (a new topology rebuilds the matrix
/// pattern and drops the warm start ws.dv). Call it before restoring ws.dv from a saved state, so a
/// resumed step starts from the same warm start as the uninterrupted one.
void prepareClothWorkspace(const ClothBody& body, ClothWorkspace& ws);


/// One step of dt: backward Euler (M + dt alpha M + (dt^2 + dt beta) H) dv = dt (f - (dt + beta) H v
/// - alpha M v) with f = elastic + bending + gravity and H a positive semidefinite stiffness (the
/// membrane linearised about the current rotation plus the clamped geometric stiffness of tension,
/// rank-one Gauss-Newton bending), solved by PCG with a multilevel preconditioner (block Jacobi plus
/// two aggregation coarse spaces, cloth.cpp) warm-started from the last dv, pinned
/// vertices filtered out; then collisions on the new velocities (collision.h) and x += dt v.
/// Pinned vertices are static (velocity zero). The workspace rebuilds itself if the triangles change.
ClothStepStats stepCloth(ClothBody& body, const ClothParams& params, const std::vector<ShapeDef>& obstacles,
                         double dt, ClothWorkspace& ws);

}  // namespace mb
