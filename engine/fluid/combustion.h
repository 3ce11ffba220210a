#pragma once
/// \file
/// Fire after Nguyen, Fedkiw, Jensen 2002 ("Physically based modeling and animation of fire"), as used
/// in the paper's section VII: a level set phi tracks the blue core of unburnt gaseous fuel, the front
/// moves into the fuel at the flame speed S, the gas expands across the front (a divergence source for
/// the projection), and the hot products carry a reaction coordinate Y, temperature and soot.
///
/// Conventions: phi is cell-centred, a signed distance in world units, phi < 0 inside the fuel.
/// Y (the "reaction coordinate", a cell-centred scalar) is advected with the flow by the caller like any
/// scalar. combust() sets Y = 1 in the fuel; in the products it decreases at rate k (Y_t = -k), so Y is 1
/// where the front has just passed and measures the time since burning. Temperature follows Nguyen's
/// curve of Y: in products with Y >= coolingStartY it rises linearly from T_ignition (Y = 1) to T_max
/// (Y = coolingStartY); below that the gas cools radiatively, T_t = -c_T ((T - T_amb)/(T_max - T_amb))^4.

#include "engine/fluid/advection.h"
#include "engine/grid/array3.h"
#include "engine/grid/grid.h"

namespace mb {

/// Parameters of the fire model (SI units, K for temperatures).
struct FireParams {
  double flameSpeed = 0.5;            ///< S: normal speed of the front into the fuel, m/s
  double densityRatio = 5.0;          ///< rho_fuel / rho_products (>= 1); 1 disables expansion
  double ambientTemperature = 293.15, ignitionTemperature = 600, maxTemperature = 1800;  ///< K
  double coolingConstant = 3000;      ///< c_T in T_t = -c_T ((T - T_amb)/(T_max - T_amb))^4, K/s
  double reactionRate = 1.0;          ///< k in Y_t = -k in the products, 1/s
  double coolingStartY = 0.9;         ///< Y at which the temperature curve peaks at T_max and cooling begins
  double sootYield = 1.0;             ///< soot density produced per unit of Y consumed
  double bandWidth = 1.5;             ///< half width of the smeared delta (expansion source), in cells
};

/// Moves the fuel level set with the flow and burns it: phi_t + u.grad phi = S |grad phi| (the front
/// moves with w = u - S n, n = grad phi/|grad phi|, Nguyen et al. 2002 eq. 1-2). Split in two passes:
/// phi is advected by u into `scratch` (the given scheme, boundary: outside the domain -> +bandWidth cells,
/// i.e. no fuel), then burnFuelFront(scratch -> phiOut). advectScalar's MacCormack scratch is phiOut itself
/// before being overwritten. phi must not alias phiOut or scratch. The fire of a scene does the two passes
/// in two systems: the advection rides in advect_scalars with the other cell scalars (one backtrace for
/// all, one visibility pass at the shells), the burning in blue_core (systems/fire.cpp).
void advectFuel(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w, double dt,
                AdvectionScheme scheme, const FireParams& p, const Array3f& phi, Array3f& phiOut, Array3f& scratch);

/// The burning half of advectFuel: phiOut = advected + dt S |grad advected| with Godunov upwinding of
/// second-order ENO one-sided differences (Osher & Fedkiw 2003 eq. 6.3-6.4 and section 3.3; the front
/// advances into phi < 0). In quiescent gas a fuel sphere keeps r(t) = r0 - S t to ~0.05 dx down to
/// r ~ 2 dx. Needs dt S <= dx for the explicit normal-speed step. advected must not alias phiOut.
void burnFuelFront(const GridShape& g, double dt, const FireParams& p, const Array3f& advected, Array3f& phiOut);

/// One substep of the reaction (see the file comment for the rules), cell by cell:
/// Y = 1 in fuel (phi <= 0); in products Y -= k dt (>= 0), soot += sootYield * (Y consumed),
/// T follows Nguyen's curve and is kept in [T_amb, T_max]. Then adds the expansion source
/// divergenceSource += (densityRatio - 1) S delta_eps(phi - eps) |grad phi| (1 - kappa phi/2)^2, with the cosine
/// delta of half width eps = bandWidth dx shifted into the products (see combustion.cpp); its volume integral is (densityRatio - 1) S times the front area, the volume rate
/// of expansion from the jump condition V_products - V_fuel = (rho_f/rho_p - 1) S (Nguyen et al. eq. 5).
/// divergenceSource is added to (other sources add to it too); the caller zeroes it each substep.
void combust(const GridShape& g, double dt, const FireParams& p, const Array3f& phi, Array3f& reaction,
             Array3f& temperature, Array3f& soot, Array3f& divergenceSource);

/// The volume integral of divergenceSource-like fields: sum of a * dx^3, deterministic.
double volumeIntegral(const GridShape& g, const Array3f& a);

}  // namespace mb
