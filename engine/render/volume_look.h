#pragma once
/// \file
/// How smoke and fire look in the preview: plain numbers that the volume marcher
/// (engine/io/vdb_render.h) applies, and the blackbody colour of hot gas.
#include <algorithm>
#include <cmath>

#include "engine/grid/grid.h"

namespace mb {

struct VolumeLook {
  double smokeExtinction = 25.0;      ///< 1/m per unit of smoke density (absorption plus scattering)
  Vec3d smokeColor = Vec3d(0.62, 0.62, 0.64);  ///< light the smoke scatters toward the eye (uniform sky)
  double ambientTemperature = 293.15; ///< K: the temperature grid's background, no glow
  double glowTemperature = 700.0;     ///< K: gas below this does not glow
  double maxTemperature = 2000.0;     ///< K: where the glow reaches `emission`
  double emission = 6.0;              ///< radiance per metre of gas at maxTemperature
  double flameBoost = 2.0;            ///< extra glow where the flame's reaction coordinate Y is 1
  Vec3d coreColor = Vec3d(0.15, 0.35, 1.0);  ///< the blue core (inside the fuel level set), per metre
  double stepVoxels = 1.0;            ///< marching step in voxels
};

/// The colour of a blackbody at T kelvin, brightest component 1: Planck's law B(lambda, T) sampled at
/// one wavelength per sRGB primary (610, 550, 465 nm), which is enough for a preview (dull red at
/// 1000 K, orange-yellow at 2000 K, near white at 6500 K).
inline Vec3d blackbodyColor(double kelvin) {
  const double T = std::max(kelvin, 500.0);
  constexpr double c2 = 1.4388e-2;  // h c / k, m K
  const auto planck = [T](double lambda) { return 1.0 / (std::pow(lambda, 5) * std::expm1(c2 / (lambda * T))); };
  const Vec3d c(planck(610e-9), planck(550e-9), planck(465e-9));
  return c / c.maxCoeff();
}

}  // namespace mb
