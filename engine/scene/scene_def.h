#pragma once
/// \file
/// Definition structs of a scene, with their defaults (Box2D's b2DefaultBodyDef idea). The JSON loader
/// fills exactly these structs, so a scene file and C++ code build identical simulations; validate()
/// refuses a bad definition before anything is allocated or written.
#include <array>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/grid/grid.h"
#include "engine/levelset/shape.h"

namespace mb {

/// A bad scene: `path` is the JSON pointer of the offending field (e.g. "/sources/0/shape/radius").
struct SceneError : std::runtime_error {
  SceneError(std::string path, const std::string& what)
      : std::runtime_error(path.empty() ? what : path + ": " + what), path(std::move(path)) {}
  std::string path;
};

enum class AdvectionKind { SemiLagrangian, MacCormack };
enum class PressureMethod { MGPCG, Cholmod };
/// What a pressure solve that stops at max_iterations above its tolerance does: Warn counts it in
/// stats.jsonl (pressure_unconverged) and warns on stderr once per frame; Error stops the bake.
enum class UnconvergedPolicy { Warn, Error };

/// The Eulerian fluid domain: a uniform MAC grid.
struct FluidDef {
  Vec3d origin = Vec3d::Zero();
  Vec3d size = Vec3d(1.0, 2.0, 1.0);   ///< m; cells are cubes of dx = size.x / resolution
  int resolution = 32;                  ///< cells along x; y and z follow from size
  DomainBoundary boundary = {BoundaryKind::Wall, BoundaryKind::Wall, BoundaryKind::Wall,
                             BoundaryKind::Open, BoundaryKind::Wall, BoundaryKind::Wall};
  Vec3d gravity = Vec3d(0, -9.81, 0);   ///< m/s^2; its direction defines "up" for buoyancy
  double ambientTemperature = 293.15;   ///< K
  double density = 1.0;                 ///< kg/m^3 of the gas, scales the pressure only
  double specificHeat = 1005.0;         ///< J/(kg K) of the gas: the heat an air cell gives a melting solid
  // Smoke (Fedkiw, Stam, Jensen 2001, eq. 8): f = (-alpha * rho_smoke + beta * (T - T_amb)) * up.
  double buoyancyDensity = 0.08;        ///< alpha, m^4/(kg s^2)
  double buoyancyTemperature = 0.015;   ///< beta, m/(s^2 K)
  double vorticity = 0.25;              ///< epsilon of vorticity confinement (FSJ 2001 eq. 11)
  double temperatureCooling = 0.0;      ///< 1/s, Newtonian relaxation of T toward ambient (0 = none)
  double densityDecay = 0.0;            ///< 1/s, exponential decay of smoke density (0 = none)
  AdvectionKind advection = AdvectionKind::MacCormack;
  PressureMethod pressureMethod = PressureMethod::MGPCG;
  double pressureTolerance = 1e-6;      ///< relative residual of the pressure solve
  int pressureMaxIterations = 100;
  UnconvergedPolicy pressureUnconverged = UnconvergedPolicy::Warn;  ///< fluid.pressure.unconverged

  GridShape shape() const;              ///< the grid this definition resolves to
};

/// Fire after Nguyen, Fedkiw, Jensen 2002. Present only in scenes that burn.
struct FireDef {
  double flameSpeed = 0.5;              ///< S, m/s: the blue core's front moves into the fuel at S
  double densityRatio = 5.0;            ///< rho_fuel / rho_products; the expansion is (ratio - 1) S
  double ignitionTemperature = 700.0;   ///< K
  double maxTemperature = 2000.0;       ///< K
  double coolingConstant = 3000.0;      ///< c_T, K/s
  double reactionRate = 1.0;            ///< k, 1/s: products' reaction coordinate Y decays at k
  double sootYield = 0.5;               ///< smoke density per unit of Y consumed
};

enum class SourceKind { Smoke, Fuel, Liquid, Sink };

/// An emitter. Smoke: adds `rate` kg/m^3 of smoke density per second inside the shape and holds the
/// temperature there at `temperature`. Fuel: unions the shape into the blue core and injects gaseous
/// fuel at `rate` m^3/s as a divergence source spread over the shape (the mechanism that burning solids
/// use too, paper section VII). Liquid (scenes with a liquid): unions the shape into the liquid and holds
/// its temperature there (the paper's stream of hot water, Fig. 8-9); `rate` is unused, the inflow is
/// the shape's area times `velocity`. Sink: removes the liquid inside the shape. All but Sink set the
/// face velocities inside the shape to `velocity`.
struct SourceDef {
  std::string name;
  SourceKind kind = SourceKind::Smoke;
  ShapeDef shape;
  double rate = 1.0;
  Vec3d velocity = Vec3d::Zero();
  double temperature = 600.0;           ///< K
  double start = 0.0;                   ///< s
  double end = std::numeric_limits<double>::infinity();  ///< s
};

/// A static obstacle: cells whose centre is inside are solid (Neumann walls for the pressure).
struct ObstacleDef {
  std::string name;
  ShapeDef shape;
};

/// How a solid moves (paper section V): kinematic solids stay where their shape puts them; deformable
/// ones are hyperelastic finite elements on their red-green mesh (engine/dynamics/fem.h); rigid ones
/// move as one body whose mass and inertia come from the embedded surface (engine/dynamics/rigid.h).
enum class SolidMotionKind { Kinematic, Deformable, Rigid };

/// Material and contact parameters of a solid that moves. Young's modulus, Poisson's ratio and the
/// Rayleigh damping apply to deformable solids, restitution to rigid ones; density and friction to both.
struct SolidDynamicsDef {
  SolidMotionKind kind = SolidMotionKind::Kinematic;
  double density = 1000.0;              ///< kg/m^3
  double youngsModulus = 1e5;           ///< Pa
  double poissonRatio = 0.3;
  double massDamping = 0.0;             ///< Rayleigh alpha, 1/s
  double stiffnessDamping = 0.0;        ///< Rayleigh beta, s
  double friction = 0.5;                ///< Coulomb coefficient (combined with an object's as the max)
  double restitution = 0.3;             ///< rigid collisions
  Vec3d velocity = Vec3d::Zero();       ///< m/s at t = 0
  Vec3d angularVelocity = Vec3d::Zero();///< rad/s at t = 0 (about the centre of mass)
  /// The solid starts turned about its centre of mass by this rotation from where `shape` puts it
  /// (shapes are axis-aligned: a cube resting on a tilted plane is a turned box).
  Vec3d rotationAxis = Vec3d::UnitY();
  double rotationDegrees = 0.0;
};

/// A kinematic collision object for the solids and shells (issue 5): the ground, a table, a tilted
/// plane, a sphere to drape cloth over. Its shape moves rigidly along a keyframed translation (none:
/// static). It is never pushed, and it is not a fluid obstacle (that is ObstacleDef).
struct KinematicDef {
  std::string name;
  ShapeDef shape;
  double friction = 0.5;
  std::vector<std::pair<double, Vec3d>> path;  ///< (time s, offset m), sorted by time
};

/// A solid, meshed on a BCC lattice with red-green refinement near its boundary (paper section IV),
/// its boundary the zero set of a level set in material space. It melts at a constant rate (the paper's
/// single torus, Fig. 7) or at a temperature-driven speed, and moves as `dynamics` says.
struct SolidDef {
  std::string name;
  ShapeDef shape;                      ///< the solid at t = 0, world = material coordinates
  double latticeSpacing = 0.04;        ///< h0, m: edge of the coarse BCC cubes
  int refinementLevels = 2;            ///< red refinement levels near the boundary (finest h0 / 2^levels)
  double meltRate = 0.0;               ///< m/s, constant normal speed of the melting front (phi += rate dt)
  double temperature = 273.15;         ///< K, initial node temperature
  /// Melting driven by temperature (paper section IX): the front moves inward along the normal at
  /// meltRate + meltCoefficient * max(0, T - meltTemperature).
  double meltCoefficient = 0.0;        ///< m/(s K)
  double meltTemperature = 273.15;     ///< K
  /// A procedural heat source, as in the paper's Fig. 10 ("large in a band near the table"): material
  /// below world height `hotBandHeight` is held at `hotBandTemperature`. Absent when height is -inf.
  double hotBandHeight = -std::numeric_limits<double>::infinity();
  double hotBandTemperature = 373.15;  ///< K
  /// A fixed region that does not melt (CSG union with the evolving level set, paper section IX).
  std::optional<ShapeDef> keep;
  SolidDynamicsDef dynamics;           ///< kind Kinematic: the solid does not move
  /// Heat from the fluid around the solid: the nodes within one fluid cell of its surface relax toward the
  /// fluid's temperature one cell outside the surface at this rate (1/s; 0: none), dT/dt = k (T_f - T).
  double heatTransferRate = 0.0;
  /// Conduction through the mesh, dT/dt = alpha lap T (m^2/s; 0: none; ice 1.2e-6, wax 1e-7): nodes far
  /// from the fluid follow their neighbours, so a large block warms from the outside in.
  double thermalDiffusivity = 0.0;
  /// Latent heat of fusion, J/kg (0: off, the paper's model; ice 3.34e5). Beyond the paper (issue 12): each
  /// substep the volume the material level set lost at each point of the front (its solid fraction
  /// clamp(1/2 - phi/unit, 0, 1) times unit^3) takes latentHeat * dynamics.density per m^3 from the fluid one
  /// cell outside the surface there (where the node heat exchange reads), which cools no further than
  /// meltTemperature; what it cannot give is counted (stats.jsonl latent_heat_unmet).
  double latentHeat = 0.0;
  /// The node temperatures change during the run: exchange with the fluid, conduction, or a hot band
  /// (held at its temperature wherever the solid's nodes are below its height in the world).
  bool exchangesHeat() const {
    return heatTransferRate > 0 || thermalDiffusivity > 0 || std::isfinite(hotBandHeight);
  }
  /// What melts becomes liquid (paper section VI): the solid holds liquid particles that leave it as the
  /// front passes them. false: what melts vanishes (a solid that only erodes).
  bool meltIntoLiquid = true;
  /// The front can move (a melt rate or a temperature-driven speed).
  bool melts() const { return meltRate > 0 || meltCoefficient > 0; }
  /// It melts and its melt becomes liquid.
  bool makesLiquid() const { return meltIntoLiquid && melts(); }
};

/// A shell that moves as cloth or paper (paper section III and Figs. 1, 12, 14): corotated membrane,
/// dihedral bending, implicit integration, contact with the kinematic objects and with itself. Pins
/// hold the nodes within pinRadius of material points (x, y from the sheet's centre): the burning sheet
/// hangs from its four corners.
struct ClothDef {
  double density = 0.1;                 ///< kg/m^2
  double stretchStiffness = 1000.0;     ///< N/m: Young's modulus times thickness
  double poissonRatio = 0.3;
  double bendingStiffness = 1e-4;       ///< N m
  double massDamping = 0.0;             ///< 1/s
  double stiffnessDamping = 0.0;        ///< s
  double friction = 0.3;
  double thickness = 0.004;             ///< m, kept between cloth parts and from objects
  bool selfCollision = true;
  std::vector<Vec3d> pins;              ///< material (x, y); z unused
  double pinRadius = 0.0;               ///< m; 0: the nearest lattice node of each pin point
};

/// A shell that catches fire (paper section IX): each point of the sheet's material lattice carries a
/// temperature that relaxes toward the air's on both sides of the sheet, ignites at the ignition
/// temperature, and then advances its reaction coordinate Y at burnRate to yMax (full combustion); the
/// sheet's level set is Y - Ymax, so it erodes once the reaction completes. While a point burns the fluid
/// gets gaseous fuel around it (section VII: a fuel band of 2 cells on each side of the sheet and a
/// divergence source in one of 2.5 cells), fuelYield m^3 of gas per m^2 of sheet over its whole reaction.
/// The shell's `keep` region does not burn and sources no fuel (Fig. 12).
struct ShellCombustionDef {
  double heatTransferRate = 2.0;      ///< k, 1/s: dT/dt = k (T_air - T)
  double ignitionTemperature = 506.0; ///< K (paper's autoignition point, 233 C)
  double burnRate = 0.5;              ///< dY/dt once ignited, 1/s (full combustion after yMax / burnRate s)
  double yMax = 1.0;                  ///< Y of full combustion
  double fuelYield = 0.1;             ///< m^3 of gaseous fuel per m^2 of sheet burnt (the artist's scale)
  /// A point lit at a time (a match): at `time` the lattice points within `radius` of material (x, y)
  /// reach the ignition temperature.
  struct Ignition {
    Vec3d point = Vec3d::Zero();      ///< material (x, y) from the sheet's centre; z unused
    double time = 0.0;                ///< s
    double radius = 0.0;              ///< m; 0: the lattice point nearest to `point`
  };
  std::vector<Ignition> ignite;
};

/// A thin shell (paper section III): a rectangular sheet meshed in 2D material coordinates on a BCS
/// lattice with red-green refinement, mapped onto a plane in the world (where it stays unless it is
/// cloth); its boundary is set by its combustion (ShellCombustionDef), or procedurally by a burnt-away
/// disc growing from a point (the solid only loses material).
struct ShellDef {
  std::string name;
  double width = 1.0, height = 0.6;    ///< m, material extent along the sheet's u and v axes
  Vec3d center = Vec3d(0.5, 0.5, 0.5); ///< world position of the sheet's centre
  Vec3d uAxis = Vec3d::UnitX();        ///< world direction of material x (unit)
  Vec3d vAxis = Vec3d::UnitY();        ///< world direction of material y (unit, normal to uAxis)
  double latticeSpacing = 0.05;        ///< h0, m: edge of the coarse BCS squares
  int refinementLevels = 2;
  // The burnt region: a disc in material coordinates (relative to the sheet's centre) whose radius
  // grows at burnSpeed from burnStart on.
  Vec3d burnPoint = Vec3d::Zero();     ///< material (x, y); z unused
  double burnSpeed = 0.0;              ///< m/s
  double burnStart = 0.0;              ///< s
  double temperature = 293.15;         ///< K, node temperature
  /// A fixed region that does not burn, in material coordinates (x, y, 0) from the sheet's centre:
  /// the paper's Fig. 12 prescores part of a sheet this way (CSG union with a fixed shape).
  std::optional<ShapeDef> keep;
  std::optional<ClothDef> cloth;       ///< present: the sheet moves as cloth (engine/dynamics/cloth.h)
  std::optional<ShellCombustionDef> combustion;  ///< present: the sheet catches fire and burns into gas
};

/// A velocity field prescribed instead of solved for: the validation cases by which level-set methods
/// are judged (Enright, Fedkiw, Ferziger, Mitchell 2002, section 5).
enum class PrescribedFlow {
  Rotation,      ///< rigid rotation about `axis` through `center` at `angularVelocity` (Zalesak's disk and sphere)
  SingleVortex,  ///< the 2D single vortex in the xy plane of the unit square, reversed with period `period`
  Deformation,   ///< LeVeque's 3D deformation of the unit cube (Enright section 5.3), period `period`
};

struct PrescribedVelocityDef {
  PrescribedFlow flow = PrescribedFlow::Rotation;
  Vec3d center = Vec3d(0.5, 0.5, 0.5);
  Vec3d axis = Vec3d::UnitZ();         ///< unit
  double angularVelocity = 0.0;        ///< rad/s
  double period = 8.0;                 ///< s (single vortex, deformation)
};

/// Volume control of a liquid (Kim, Liu, Llamas, Jiao, Rossignac 2007, "Simulation of bubbles in foam with
/// the volume control method", section 4): a uniform divergence c = -(k_P x + k_I int x dt) / (1 + x) in
/// the liquid's cells, x = (V - V_target) / V_target the relative volume error (V: the level set's volume,
/// plus the spray's with countSpray), fed to the projection as a divergence source, so the liquid's own
/// flow restores the volume the level set's advection loses. V_target is the volume at t = 0 plus what
/// sources add (the liquid their velocity pushes out of their region, and their region's first fill) and
/// sinks remove (the emission's change), so inflow and outflow are never fought (systems/liquid.cpp).
struct LiquidVolumeControlDef {
  bool enabled = false;
  /// k_P, 1/s: the error decays by e in 1/k_P s. Kim et al. pick k_P = 2.3 / (25 dt) (90% of the error
  /// gone in 25 steps); 4.4 /s is that at dt = 1/48 s, the default max_dt. A loss at rate r (1/s) leaves
  /// an error of about r / k_P until the integral catches up: the dam break, which loses 20-30%/s while
  /// its pile collapses, needs 40-50 /s for 1% (scenes/dam_break.json: 50, worst 0.46% at 32 x 16 x 16;
  /// 40 gave 0.66-0.98% as the solver changed, the error being chaotic). The divergence acts on the
  /// volume one substep later, so k_P dt should stay about 1 or less (at dt = max_dt: 1.04 for 50).
  double proportionalGain = 4.4;
  /// k_I, 1/s^2: removes a steady loss rate. Kim et al.: k_I = (k_P / 8)^2 (0.3 for the default k_P);
  /// k_P^2 / 4 is the critically damped choice (the dam break's 625).
  double integralGain = 0.3;
  /// true: V is the level set's volume plus the spray's (the liquid's mass: droplets in flight are liquid
  /// too); false: the level set's alone (the surface keeps its volume and the spray comes on top of it).
  bool countSpray = true;
};

/// A liquid (paper section VI): the zero set of a cell-centred level set, corrected by the particle
/// level set (Enright et al. 2002), with removed particles as spray; free surface at ambient pressure.
struct LiquidDef {
  std::optional<ShapeDef> shape;       ///< the liquid at t = 0 (none: the scene starts dry)
  double density = 1000.0;             ///< kg/m^3
  double temperature = 293.15;         ///< K, of the liquid at t = 0 (advected with it)
  double specificHeat = 4186.0;        ///< J/(kg K): the heat a liquid cell gives a melting solid (latent heat)
  bool particles = true;               ///< the particle level set; false: the plain level set
  int particlesPerCell = 64;           ///< per band cell (Enright: 64 in 3D)
  int reseedEvery = 1;                 ///< frames between reseedings
  std::optional<PrescribedVelocityDef> velocity;  ///< validation modes: no pressure solve
  LiquidVolumeControlDef volumeControl;            ///< off by default; needs the solver (no `velocity`)
};

/// How solids and fluids meet (paper section VIII). OneWay: every solid (deformable, rigid, shell,
/// kinematic object) is a moving boundary of the fluid, which sees its embedded surface and its effective
/// velocity; the fluid exerts no force on it. TwoWay: also the fluid's coupling pressure (Guendelman et al.
/// 2005) pushes the deformable and rigid solids. None: they pass through each other (the solids are
/// still the solids' own collision objects). Auto (the default) resolves to TwoWay when a solid of the
/// scene is deformable or rigid, else OneWay (resolvedCoupling(); the loader and Simulation resolve it).
enum class CouplingKind { Auto, None, OneWay, TwoWay };

/// Where the preview looks from (engine/render/preview.h): a pinhole camera. Absent from a scene: the
/// preview frames the whole domain from its front (+z side), looking along -z.
struct CameraDef {
  Vec3d position = Vec3d(0.5, 1.0, 4.0);  ///< m, world
  Vec3d lookAt = Vec3d(0.5, 1.0, 0.5);    ///< m, world; must differ from position
  double fov = 40.0;                       ///< degrees, vertical field of view, in (0, 180)
};

struct OutputDef {
  bool vdb = true;
  int checkpointEvery = 1;              ///< frames between checkpoints (resume goes back to the last one)
  int keepCheckpoints = 2;              ///< most recent checkpoints kept on disk; 0 keeps all
};

struct SceneDef {
  std::string name = "scene";
  double fps = 24.0;
  int frames = 24;
  double cfl = 2.0;                     ///< substep dt <= cfl * dx / max speed
  double maxDt = 1.0 / 48.0;            ///< s, upper bound of a substep
  FluidDef fluid;
  std::optional<FireDef> fire;
  std::vector<SourceDef> sources;
  std::vector<ObstacleDef> obstacles;
  std::vector<SolidDef> solids;
  std::vector<ShellDef> shells;
  std::vector<KinematicDef> kinematics;  ///< collision objects of the moving solids and shells
  std::optional<LiquidDef> liquid;
  CouplingKind coupling = CouplingKind::Auto;
  /// Two-way coupling's u_old in the solid: true, its velocity predicted over the substep from the last
  /// step's acceleration without the fluid's force (the paper's improvement, components/coupling_forces.h);
  /// false, its effective velocity alone (the method of Guendelman et al. 2005 that the paper improves).
  bool couplingPredictVelocity = true;
  /// Two-way coupling's rigid bodies in the coupling solve: false, a fluid of their density (the paper's
  /// section VIII, as for the deformable bodies); true, rigid (their six velocities eliminated into the
  /// pressure equation with the faces shared by volume fraction, Batty, Bertails, Bridson 2007;
  /// engine/fluid/coupling.h RigidCouplingBody): light bodies float at their draft, but a melting ice
  /// cube starts to tumble in it (docs/VALIDATION.md), so it is not the default.
  bool couplingRigidVariational = false;
  OutputDef output;
  std::optional<CameraDef> camera;      ///< the preview's camera (none: the domain framed from the front)
};

/// scene.coupling, with Auto resolved: TwoWay when a solid of the scene is deformable or rigid or a shell
/// is cloth, else OneWay.
CouplingKind resolvedCoupling(const SceneDef& scene);

/// scene.liquid, or, when the scene has none and a solid melts into liquid, the liquid its melt becomes
/// (paper section VI): the defaults, at the first such solid's density (when it moves; else water's) and
/// melting temperature, starting dry.
std::optional<LiquidDef> resolvedLiquid(const SceneDef& scene);

/// scene.fire, or, when the scene has none and a shell can burn, the defaults (its gas must burn).
std::optional<FireDef> resolvedFire(const SceneDef& scene);

/// Throws SceneError naming the first bad field. Called by the loader and by Simulation's constructor.
void validate(const SceneDef& scene);

/// Estimated peak memory of a run of this scene, in bytes (fields, workspaces, solver hierarchy).
std::size_t estimateMemory(const SceneDef& scene);

}  // namespace mb
