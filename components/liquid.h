#pragma once
/// \file
/// The liquid of a scene (paper section VI): its level set on the fluid's cells and the particle level
/// set's marker particles (Enright et al. 2002). Both live on the fluid entity.
#include <vector>

#include "engine/core/fields.h"
#include "engine/grid/array3.h"
#include "engine/particles/particle_level_set.h"
#include "engine/particles/removed_particles.h"

namespace mb {

/// phi < 0 is liquid, cell-centred, a signed distance near the surface (world units).
struct LiquidLevelSet {
  static constexpr const char* kName = "LiquidLevelSet";
  Array3f phi;
  void visitFields(FieldVisitor& out) { out.grid("phi", phi, FieldRole::State); }
};

/// The particle level set's positive and negative particles. Their number changes every reseeding, so
/// the arrays are variable-length state (checkpointed, hashed, restored by length).
struct LiquidParticles {
  static constexpr const char* kName = "LiquidParticles";
  ParticleSet set;
  void visitFields(FieldVisitor& out) {
    out.points("position", set.position, FieldRole::State);
    out.values("radius", set.radius, FieldRole::State);
    out.values("sign", set.sign, FieldRole::State);
    out.values("removed", set.removed, FieldRole::State);
  }
};

/// The volume controller's state (Kim et al. 2007; LiquidVolumeControlDef): checkpointed, so a resumed
/// run continues the same integral. Present only when the scene turns volume control on.
struct LiquidVolumeControl {
  static constexpr const char* kName = "LiquidVolumeControl";
  /// [0] target volume V_target (m^3): the start's plus what sources added and sinks removed;
  /// [1] the integral of the relative error x over time (s);
  /// [2] the liquid's volume (level set plus spray, m^3) the last projection measured, so the next
  ///     substep can tell the emission's change from the liquid's own;
  /// [3 + n] 1 once source n (the scene's sources, in order) has run: its first substep fills its region.
  std::vector<double> state = std::vector<double>(3, 0.0);
  double& target() { return state[0]; }
  double& integral() { return state[1]; }
  double& measured() { return state[2]; }
  void visitFields(FieldVisitor& out) { out.values("state", state, FieldRole::State); }
};

/// Removed (spray) particles: escaped from the particle level set, or shed by a melting solid (paper
/// section VI). They fly ballistically until they fall back into the liquid or make liquid where they land.
struct SprayParticles {
  static constexpr const char* kName = "SprayParticles";
  RemovedParticles set;
  void visitFields(FieldVisitor& out) {
    out.points("position", set.position, FieldRole::State);
    out.points("velocity", set.velocity, FieldRole::State);
    out.values("radius", set.radius, FieldRole::State);
  }
};

}  // namespace mb
