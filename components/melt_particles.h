#pragma once
/// \file
/// The liquid a melting solid still holds (paper section VI, Fig. 11): particles seeded in material space
/// at the start, at the particle level set's density, that leave the solid as removed liquid particles
/// once the material level set has passed them (engine/particles/melt_particles.h). On the solid's
/// entity, for solids that melt into liquid.
#include <cstdint>
#include <vector>

#include "engine/core/fields.h"
#include "engine/particles/melt_particles.h"

namespace mb {

struct MeltParticles {
  static constexpr const char* kName = "MeltParticles";
  MeltParticleArrays set;  ///< material positions and radii; radius < 0: left (a slot until compaction)
  /// [0] particles that have left the solid so far (State): times particleVolume, the liquid it made.
  std::vector<std::int64_t> released{0};
  double particleVolume = 0;  ///< m^3 one particle stands for: dx^3 / particles_per_cell of the liquid
  /// Latent heat (SolidDef::latentHeat > 0; State): [0] J the melting front took from the fluid so far, [1]
  /// J it needed and the fluid could not give (the cells beside it were at the melting temperature).
  std::vector<double> latentHeat{0.0, 0.0};
  MeltParticleIndex index;    ///< derived: rebuilt after a load
  std::size_t holes = 0;      ///< derived: particles with radius < 0 (recounted after a load)

  double meltedVolume() const { return double(released.at(0)) * particleVolume; }
  void visitFields(FieldVisitor& out) {
    out.points("position", set.position, FieldRole::State);
    out.values("radius", set.radius, FieldRole::State);
    out.values("released", released, FieldRole::State);
    out.values("latent_heat", latentHeat, FieldRole::State);
    index.valid = false;
  }
};

}  // namespace mb
