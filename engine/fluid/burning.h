#pragma once
/// \file
/// Burning thin shells (paper sections VII and IX): the sheet's temperature relaxes toward the air's, a
/// point ignites at the ignition temperature and its reaction coordinate Y then advances to Ymax (full
/// combustion; the solid's level set is Y - Ymax, so the sheet erodes once the reaction completes); and
/// around the burning region the fluid gets a band of gaseous fuel with a positive divergence, so the
/// fuel moves outward at the rate the sheet turns into gas. The tools here know nothing of the World:
/// systems/burn.cpp gives them the sheet's lattice, its world positions and the fluid's grids.
#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"

namespace mb {

/// The ignition model of section IX, per shell.
struct ShellReactionParams {
  double heatTransferRate = 2.0;        ///< k, 1/s: dT/dt = k (T_air - T)
  double ignitionTemperature = 550.0;   ///< K: a point with T >= this ignites (and stays ignited)
  double burnRate = 0.5;                ///< dY/dt of an ignited point, 1/s
  double yMax = 1.0;                    ///< Y of full combustion
};

/// One substep of the reaction at the points of a shell's material lattice. A point is ignited once
/// Y > 0; one that is not ignites when its temperature at the start of the substep has reached the
/// ignition temperature. Points still reacting (Y < yMax) relax exactly toward airT where it is finite,
/// T <- airT + (T - airT) exp(-k dt) (a point with no air sample, NaN, keeps its T). An ignited point's
/// Y advances by burnRate dt. The reaction is complete at yMax; Y goes on to 2 yMax so that the sheet's
/// level set Y - Ymax turns positive where the material has gone (a zero there would leave degenerate
/// slivers at the boundary), but only the part below yMax releases gas. Points of weight 0 (off the
/// sheet, or not flammable) never change. Returns the area of sheet consumed over the substep,
/// sum of weight * dY / yMax over Y < yMax (m^2 when weight is the point's area).
/// Parallel, deterministic at any thread count.
double stepShellReaction(const ShellReactionParams& p, double dt, std::span<const float> weight,
                         std::span<const float> airT, std::span<float> temperature, std::span<float> reaction);

/// The area each lattice point of a (nx, ny) grid of spacing `unit` from `origin` stands for inside the
/// rectangle [-half, half] (its dual cell's overlap with it, so the weights sum to the rectangle's area).
void latticeAreaWeights(int nx, int ny, double unit, const std::array<double, 2>& origin,
                        const std::array<double, 2>& half, std::vector<float>& weight);

/// Reused buffers of sourceFuelBand (grid-sized once, then only the touched cells are reset).
struct FuelBandWorkspace {
  Array3f distance;                                 ///< +inf away from the band
  std::vector<std::vector<std::uint32_t>> touched;  ///< per z-slab block, the cells given a distance
};

/// Section VII's fuel from a burning sheet: the cells whose centre lies within fuelBand of the given
/// triangles (world positions) become fuel, fuelPhi = min(fuelPhi, d - fuelBand) (a CSG union with the
/// band), with the products' reaction coordinate 1 and at least gasTemperature; the cells within divBand
/// share volumeRate (m^3/s of gas) as a uniform divergence, div += volumeRate / (N dx^3), so the new fuel
/// moves outward. The paper's bands are 2 and 2.5 cells. Returns the volume rate deposited: volumeRate,
/// or 0 when no cell lies within divBand (nothing is sourced then). Parallel over z-slabs,
/// deterministic at any thread count.
double sourceFuelBand(const GridShape& g, std::span<const Vec3f> vertices, std::span<const std::array<int, 3>> triangles,
                      double fuelBand, double divBand, double volumeRate, float gasTemperature, Array3f& fuelPhi,
                      Array3f& fuelReaction, Array3f& divergence, Array3f& temperature, FuelBandWorkspace& ws);

}  // namespace mb
