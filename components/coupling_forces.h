#pragma once
/// \file
/// The fluid's force on one moving solid (paper section VIII): the coupling pressure integrated over its
/// embedded surface, spread to the simulation mesh's nodes by the embedding weights (written by the
/// coupling_pressure system, read by the dynamics in the same substep), and each node's acceleration in
/// the last step from everything but that force (gravity, elasticity, contact; written by the dynamics).
/// The latter is State: the next coupling solve predicts the solid's u_old = v + dt a from it, so a
/// resumed run must have it. This is the paper's improvement ("subtract out the effects of the fluid to
/// solid pressure coupling" from the effective velocity, which keeps a neutrally buoyant body at rest) in
/// the form our order of the step needs: our solids move over the fluid's substep after the coupling
/// solve, not a step ahead, so the last step's pressure-free acceleration stands in for the step to come,
/// and the prediction holds when dt changes from one substep to the next.
#include <vector>

#include "engine/core/fields.h"

namespace mb {

struct CouplingForces {
  static constexpr const char* kName = "CouplingForces";
  std::vector<double> nodeForce;  ///< N, x y z per mesh node, rigid bodies (empty: no force this substep)
  /// m/s^2, x y z per mesh node: the coupling pressure as the material's acceleration, for deformable
  /// bodies (engine/fluid/coupling.h, pressureAccelerations; empty: no force this substep)
  std::vector<double> nodeFluidAccel;
  std::vector<double> nodeAccel;  ///< m/s^2, x y z per mesh node, the last step's (empty: gravity alone)
  /// A rigid body solved rigid in the coupling solve (engine/fluid/coupling.h RigidCouplingBody): the
  /// pressure's force (N), torque (N m) about `centre` and that centre (m), 9 values (empty: nodeForce
  /// carries the force, or none this substep).
  std::vector<double> wrench;
  void visitFields(FieldVisitor& out) {
    out.values("node_force", nodeForce, FieldRole::Transient);
    out.values("wrench", wrench, FieldRole::Transient);
    out.values("node_fluid_accel", nodeFluidAccel, FieldRole::Transient);
    out.values("node_accel", nodeAccel, FieldRole::State);
  }
};

}  // namespace mb
