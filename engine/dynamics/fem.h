#pragma once
/// \file
/// Deformable volumes: hyperelastic finite elements on the red-green tetrahedral meshes of
/// engine/mesh/tet_mesh.h, integrated with backward Euler (Losasso et al. 2006, section V: the elastic
/// tori that bounce and roll; the solids follow Irving, Teran, Fedkiw 2004 "Invertible finite elements
/// for robust simulation of large deformation", and Baraff, Witkin 1998 for the implicit step).
///
/// Material model: corotated linear elasticity, Psi(F) = mu ||F - R||^2 + lambda/2 (tr(R^T F) - 3)^2,
/// with R the closest proper rotation (det R = +1). In the diagonal space of Irving et al. (F = U S V^T
/// with det U = det V = +1, so an inverted element has one negative singular value) this is
/// Psi = mu sum (s_i - 1)^2 + lambda/2 (sum s_i - 3)^2: finite and smooth through s_i = 0 and below,
/// with a force pushing s_i back to 1. So inverted elements recover without the energy extrapolation
/// that neo-Hookean needs (ITF 2004 section 5). R is extracted by the iteration of Mueller et al. 2016
/// ("A robust method to extract the rotational part of deformations"), warm-started from the last
/// step, which always returns a proper rotation.
///
/// Step: M (v1 - v0) = dt (f(x1) - D v1 + M g), x1 = x0 + dt v1, Rayleigh damping D = alpha M + beta K,
/// solved by Newton iterations on v whose matrix M + dt D + dt^2 K uses the warped stiffness
/// K = dP/dF with R held fixed (Mueller, Gross 2004): symmetric positive semidefinite at every state,
/// so CG (block-Jacobi preconditioned) and CHOLMOD both apply. The force is the exact gradient of Psi
/// (the dR terms of dPsi/dF vanish), so the converged step is true backward Euler. Contact with
/// kinematic objects follows the solve: nodes inside an object are projected to its surface, their
/// relative normal velocity is removed (inelastic) and the tangential part gets Coulomb friction
/// (Bridson, Fedkiw, Anderson 2002, section 7.2). Nodes predicted to enter an object are also held to
/// the landing normal velocity inside the solve by a penalty (FemParams::contactPenalty), after the
/// velocity filter of Baraff and Witkin 1998 (section 5), so large steps do not crush the contact side.
///
/// Everything is deterministic at any thread count: per-element work is gathered per node or per
/// matrix block in a fixed order, and dot products use deterministicSum.
#include <array>
#include <cstdint>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "engine/dynamics/kinematic.h"
#include "engine/grid/grid.h"
#include "engine/mesh/tet_mesh.h"
#include "engine/solve/cholmod_solver.h"

namespace mb {

/// Material and mass parameters of a deformable body.
struct FemMaterial {
  double youngsModulus = 1e5;   ///< Pa
  double poissonRatio = 0.3;
  double density = 1000.0;      ///< kg/m^3
  double massDamping = 0.0;     ///< Rayleigh alpha (1/s)
  double stiffnessDamping = 0.0;///< Rayleigh beta (s)
  double friction = 0.5;        ///< Coulomb coefficient against kinematic objects
  /// Lumped masses are kept above this fraction of the mean nodal mass, so a node whose elements all
  /// but vanish (melting) keeps a finite mass and the masses change smoothly with the mesh.
  double massFloorFraction = 0.05;
  /// From a TetMesh: each element's mass is density times its embedded volume (where the nodal phi < 0),
  /// not its whole volume, so a body weighs what its surface encloses and the masses follow a melting
  /// surface smoothly, an element reaching zero before the remesh drops it (the paper's future work:
  /// "adjusting the masses of boundary points as smoothly as possible while clamping them away from zero").
  bool embeddedMass = true;
};

/// Lame parameters from Young's modulus and Poisson's ratio.
double lameMu(double youngs, double poisson);
double lameLambda(double youngs, double poisson);

/// A deformable body as flat arrays. Built once from rest positions and tetrahedra; the sparsity
/// pattern of the implicit matrix (3x3 blocks, one per pair of nodes sharing an element) and the
/// per-element slots into it are precomputed here.
struct FemBody {
  std::vector<Vec3d> restX;                  ///< material (rest) positions
  std::vector<Vec3d> x, v;                   ///< world positions, velocities
  std::vector<double> mass;                  ///< lumped, floored
  std::vector<std::uint8_t> fixed;           ///< 1 = scripted node: keeps its velocity v, x += dt v
  std::vector<std::array<int, 4>> tets;
  std::vector<Eigen::Matrix3d> DmInv;        ///< inverse rest edge matrix [X1-X0, X2-X0, X3-X0]^-1
  std::vector<double> restVolume;
  std::vector<Eigen::Matrix<double, 3, 4>> restGradient; ///< columns b_a: dF = sum_a dx_a b_a^T
  std::vector<Eigen::Quaterniond> rotation;  ///< per-element R of the last step (warm start)
  double mu = 0.0, lambda = 0.0;
  double massDamping = 0.0, stiffnessDamping = 0.0, friction = 0.5;

  // Block sparsity (row-major, columns sorted): blocks of row i are blockStart[i] .. blockStart[i+1).
  std::vector<int> blockStart, blockCol;
  std::vector<int> diagBlock;                ///< block index of (i, i)
  std::vector<int> transposeBlock;           ///< block index of (j, i) for block (i, j)
  /// Contributions to each block: entries blockContribStart[b] .. [b+1) of blockContrib, each
  /// tet * 16 + 4 a + b (local node pair), in ascending tet order (fixed summation order).
  std::vector<int> blockContribStart, blockContrib;
  /// Corners of each node: entries nodeCornerStart[i] .. [i+1) of nodeCorner, each tet * 4 + corner.
  std::vector<int> nodeCornerStart, nodeCorner;
  /// Block index of the pair (tets[t][a], tets[t][c]) at tetBlock[16 t + 4 a + c].
  std::vector<int> tetBlock;

  /// Contact points embedded in the elements (Losasso et al. 2006 section V: the embedded boundary
  /// carries contact, so an embedded solid rests on its surface, not on the mesh nodes outside it):
  /// point c lies in element contactTet[c] with barycentric weights contactBary[c]. Empty: the nodes
  /// themselves collide.
  std::vector<int> contactTet;
  std::vector<std::array<double, 4>> contactBary;

  std::size_t nodeCount() const { return x.size(); }
  std::size_t tetCount() const { return tets.size(); }
};

/// Builds a body at rest (x = rest, v = 0). Throws std::invalid_argument for a degenerate or
/// negatively oriented rest element or an out-of-range index.
/// `massVolume`, when given, holds each element's volume for its mass (default: its rest volume).
FemBody makeFemBody(const std::vector<Vec3d>& rest, const std::vector<std::array<int, 4>>& tets,
                    const FemMaterial& material, const std::vector<double>* massVolume = nullptr);
/// The same from a red-green mesh (nodeMaterial, tets); the body starts at its material position. With
/// material.embeddedMass the masses come from the embedded volume (nodePhi < 0) of each element.
FemBody makeFemBody(const TetMesh& mesh, const FemMaterial& material);

enum class FemLinearSolver { ConjugateGradient, Cholmod };

/// Parameters of one backward Euler step.
struct FemParams {
  Vec3d gravity = Vec3d(0.0, -9.81, 0.0);
  FemLinearSolver solver = FemLinearSolver::ConjugateGradient;
  int newtonIterations = 1;        ///< upper bound; stops earlier at newtonTolerance
  double newtonTolerance = 1e-6;   ///< on |residual|_inf relative to the first iteration's
  double cgTolerance = 1e-6;       ///< relative preconditioned residual
  int cgMaxIterations = 1000;
  int rotationIterations = 4;      ///< max Mueller 2016 sweeps per element per force evaluation (stops
                                   ///< once the rotation update is below 1e-9 rad; warm-started)
  double time = 0.0;               ///< time at the start of the step (kinematic paths)
  /// Contact inside the solve: at each Newton iteration, nodes whose position x0 + dt v_k is inside an
  /// object get a stiff penalty on their normal velocity (k n n^T on their diagonal block, k =
  /// contactPenalty times the block's mean diagonal) towards the velocity that lands them on the
  /// surface; a node stays active while the penalty pushes and is released when it pulls (an active
  /// set). The stopping impulse then spreads through the body within the step instead of the
  /// post-projection crushing the contact side. Large steps (1/30 s) need newtonIterations >= 3 for
  /// the active set to settle. 0 turns it off (post-projection only).
  double contactPenalty = 1e3;
  /// Stop after a Newton iteration in which no contact was active (linearised backward Euler away from
  /// contact; the iterations then serve only the contact active set).
  bool linearWithoutContact = false;
  std::size_t grain = 1024;        ///< parallel grain (0 = serial, same result)
};

/// What one step did.
struct FemStepStats {
  int newtonIterations = 0;
  int cgIterations = 0;            ///< total over Newton iterations
  double residual = 0.0;           ///< relative Newton residual before the last solve
  int contacts = 0;                ///< nodes projected out of kinematic objects
  bool solverFailed = false;       ///< CHOLMOD refused the matrix (not SPD) or CG hit its limit
};

/// Scratch memory of stepFem, allocated on first use and reused (sizes follow the body).
struct FemWorkspace {
  std::vector<Eigen::Matrix<double, 3, 4>> tetForce;  ///< per-element nodal forces
  std::vector<Eigen::Matrix<double, 3, 4>> tetG;      ///< per-element R b_a (warped gradients)
  std::vector<Vec3d> force, rhs, dv, v0, x0, tmp;
  std::vector<Eigen::Matrix3d> blocks;                ///< values of the system matrix
  std::vector<Eigen::Matrix3d> precond;               ///< inverted diagonal blocks
  std::vector<Vec3d> r, z, p, q;                      ///< CG vectors
  std::vector<SparseEntry> triplets;
  std::vector<Vec3d> contactNormal;                   ///< per contact point, where contactTarget is finite
  std::vector<double> contactTarget;                  ///< normal velocity the penalty aims at
  std::vector<double> nodeScale;                      ///< mean diagonal of each node's block (penalty scale)
  std::vector<double> contactStiffness;               ///< per contact point: the penalty k of the last solve
  std::vector<Vec3d> contactVelocity;                 ///< the object's velocity at the point
  std::vector<double> contactFriction;                ///< Coulomb coefficient of the contact
  std::vector<std::uint8_t> contactStick;             ///< 1: static friction holds the point (P = I)
  CholmodSolver cholmod;
};

/// Elastic forces f = -dE/dx at the current x into `force` (size nodeCount), updating body.rotation
/// with `rotationIterations` sweeps. Returns the elastic energy.
double computeElasticForces(FemBody& body, std::vector<Vec3d>& force, FemWorkspace& ws,
                            int rotationIterations = 4, std::size_t grain = 1024);

/// First Piola-Kirchhoff stress P = 2 mu (F - R) + lambda tr(R^T F - I) R of the corotated model.
Eigen::Matrix3d corotatedStress(const Eigen::Matrix3d& F, const Eigen::Matrix3d& R, double mu, double lambda);
/// Its energy density.
double corotatedEnergyDensity(const Eigen::Matrix3d& F, const Eigen::Matrix3d& R, double mu, double lambda);
/// Rotation part of F by the iteration of Mueller et al. 2016, starting from (and updating) R.
void extractRotation(const Eigen::Matrix3d& F, Eigen::Quaterniond& R, int iterations);

/// One backward Euler step of dt with contact against `objects` (at params.time + dt). Contact acts at
/// the nodes, or at body.contactTet/contactBary's points when there are any: a point's velocity and
/// position corrections are spread over its element's nodes in proportion to weight / mass, so the point
/// itself lands on the object (the impulse distribution of Bridson, Fedkiw, Anderson 2002, section 7.1).
FemStepStats stepFem(FemBody& body, const FemParams& params, const std::vector<KinematicObject>& objects,
                     double dt, FemWorkspace& ws);

/// Kinetic energy 1/2 sum m v^2, elastic energy (current x; rotations refreshed), gravitational
/// potential -sum m g.x.
double femKineticEnergy(const FemBody& body);
double femElasticEnergy(const FemBody& body, int rotationIterations = 8);
double femGravityEnergy(const FemBody& body, const Vec3d& gravity);

}  // namespace mb
