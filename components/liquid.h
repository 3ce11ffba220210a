#pragma once
/// \file
/// The liquid of a scene (paper section VI): its level set on the fluid's cells and the particle level
/// set's marker particles (Enright et al. 2002). Both live on the fluid entity.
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
    out.values("x", set.x, FieldRole::State);
    out.values("y", set.y, FieldRole::State);
    out.values("z", set.z, FieldRole::State);
    out.values("radius", set.radius, FieldRole::State);
    out.values("sign", set.sign, FieldRole::State);
    out.values("removed", set.removed, FieldRole::State);
  }
};

/// Removed (spray) particles: escaped from the particle level set, or shed by a melting solid (paper
/// section VI). They fly ballistically until they fall back into the liquid or make liquid where they land.
struct SprayParticles {
  static constexpr const char* kName = "SprayParticles";
  RemovedParticles set;
  void visitFields(FieldVisitor& out) {
    out.values("x", set.x, FieldRole::State);
    out.values("y", set.y, FieldRole::State);
    out.values("z", set.z, FieldRole::State);
    out.values("vx", set.vx, FieldRole::State);
    out.values("vy", set.vy, FieldRole::State);
    out.values("vz", set.vz, FieldRole::State);
    out.values("radius", set.radius, FieldRole::State);
  }
};

}  // namespace mb
