#include "engine/scene/scene_def.h"

#include "engine/io/vdb_io.h"

#include <cctype>
#include <cmath>

namespace mb {

GridShape FluidDef::shape() const {
  GridShape g;
  g.dx = size.x() / resolution;
  g.nx = resolution;
  g.ny = static_cast<int>(std::lround(size.y() / g.dx));
  g.nz = static_cast<int>(std::lround(size.z() / g.dx));
  g.origin = origin;
  return g;
}

namespace {

void positive(double v, const std::string& path) {
  if (!(v > 0)) throw SceneError(path, "must be > 0 (got " + std::to_string(v) + ")");
}
void nonNegative(double v, const std::string& path) {
  if (!(v >= 0)) throw SceneError(path, "must be >= 0 (got " + std::to_string(v) + ")");
}

void validateShape(const ShapeDef& s, const std::string& path) {
  switch (s.kind) {
    case ShapeKind::Sphere: positive(s.radius, path + "/radius"); break;
    case ShapeKind::Box:
      for (int d = 0; d < 3; ++d) positive(s.halfExtents[d], path + "/size/" + std::to_string(d));
      break;
    case ShapeKind::Cylinder:
      positive(s.radius, path + "/radius");
      positive(s.halfHeight, path + "/height");
      break;
    case ShapeKind::Torus:
      positive(s.minorRadius, path + "/minor_radius");
      if (!(s.radius > s.minorRadius)) throw SceneError(path + "/radius", "must exceed minor_radius");
      break;
    case ShapeKind::Plane: break;
    case ShapeKind::Mesh:
      if (!s.mesh || s.mesh->phi.size() == 0) throw SceneError(path + "/file", "the mesh's distance grid was not built");
      break;
    default:
      for (std::size_t i = 0; i < s.children.size(); ++i)
        validateShape(s.children[i], path + "/children/" + std::to_string(i));
  }
}

// A solid's mesher culls coarse elements by |phi| > h0, so a mesh shape's distance must be exact that far.
void checkMeshBand(const ShapeDef& s, double h0, const std::string& path) {
  if (s.kind == ShapeKind::Mesh && s.mesh && s.mesh->band * s.mesh->voxelSize < h0)
    throw SceneError(path + "/band", "band * voxel_size must reach the solid's lattice_spacing (" + std::to_string(h0) + " m)");
  for (std::size_t i = 0; i < s.children.size(); ++i) checkMeshBand(s.children[i], h0, path + "/children/" + std::to_string(i));
}

// Names that become file names: non-empty, letters, digits, '_' and '-'.
void checkFileName(const std::string& name, const std::string& path) {
  if (name.empty()) throw SceneError(path, "must not be empty (it names the output files)");
  for (char c : name)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-'))
      throw SceneError(path, "may contain only letters, digits, '_' and '-'");
}

// A solid's or shell's name: a file name, not one of the fluid's outputs, unique among solids and shells.
void checkSolidName(const SceneDef& s, const std::string& name, const std::string& path, const std::string& self) {
  checkFileName(name, path);
  if (name == "fluid" || name == "particles") throw SceneError(path, "\"" + name + "\" is reserved for the fluid outputs");
  for (std::size_t k = 0; k < s.solids.size(); ++k) {
    const std::string other = "/solids/" + std::to_string(k);
    if (other == self) break;
    if (s.solids[k].name == name) throw SceneError(path, "duplicates " + other + "/name");
  }
  if (self.rfind("/shells/", 0) != 0) return;
  for (std::size_t k = 0; k < s.shells.size(); ++k) {
    const std::string other = "/shells/" + std::to_string(k);
    if (other == self) break;
    if (s.shells[k].name == name) throw SceneError(path, "duplicates " + other + "/name");
  }
}

}  // namespace

CouplingKind resolvedCoupling(const SceneDef& scene) {
  if (scene.coupling != CouplingKind::Auto) return scene.coupling;
  for (const SolidDef& d : scene.solids)
    if (d.dynamics.kind != SolidMotionKind::Kinematic) return CouplingKind::TwoWay;
  for (const ShellDef& d : scene.shells)
    if (d.cloth) return CouplingKind::TwoWay;  // cloth moves: the gas pushes it (coupling_pressure)
  return CouplingKind::OneWay;
}

std::optional<LiquidDef> resolvedLiquid(const SceneDef& scene) {
  if (scene.liquid) return scene.liquid;
  for (const SolidDef& d : scene.solids) {
    if (!d.makesLiquid()) continue;
    LiquidDef l;
    if (d.dynamics.kind != SolidMotionKind::Kinematic) l.density = d.dynamics.density;
    l.temperature = d.meltTemperature;
    return l;
  }
  return std::nullopt;
}

std::optional<FireDef> resolvedFire(const SceneDef& scene) {
  if (scene.fire) return scene.fire;
  for (const ShellDef& sh : scene.shells)
    if (sh.combustion) return FireDef{};
  return std::nullopt;
}

void validate(const SceneDef& s) {
  checkFileName(s.name, "/name");
  positive(s.fps, "/fps");
  if (s.frames < 1) throw SceneError("/frames", "must be >= 1 (got " + std::to_string(s.frames) + ")");
  if (s.frames > 9999) throw SceneError("/frames", "must be <= 9999 (frame files have four digits)");
  positive(s.cfl, "/cfl");
  positive(s.maxDt, "/max_dt");

  const FluidDef& f = s.fluid;
  if (f.resolution < 1) throw SceneError("/fluid/resolution", "must be >= 1 (got " + std::to_string(f.resolution) + ")");
  for (int d = 0; d < 3; ++d) positive(f.size[d], "/fluid/size/" + std::to_string(d));
  const GridShape g = f.shape();
  if (g.ny < 1 || g.nz < 1) throw SceneError("/fluid/size", "gives fewer than one cell along y or z at this resolution");
  if (double(g.nx) * g.ny * g.nz > 1.2e9) throw SceneError("/fluid/resolution", "too many cells (over 1.2e9)");
  if (!(g.dx >= kVdbMinVoxelSize))
    throw SceneError("/fluid/resolution", "gives cells of " + std::to_string(g.dx) + " m, under the " +
                                              std::to_string(kVdbMinVoxelSize) + " m the OpenVDB frames can hold");
  positive(f.density, "/fluid/density");
  positive(f.specificHeat, "/fluid/specific_heat");
  positive(f.ambientTemperature, "/fluid/ambient_temperature");
  nonNegative(f.vorticity, "/fluid/vorticity");
  nonNegative(f.temperatureCooling, "/fluid/temperature_cooling");
  nonNegative(f.densityDecay, "/fluid/density_decay");
  if (!(f.pressureTolerance > 0 && f.pressureTolerance < 1))
    throw SceneError("/fluid/pressure/tolerance", "must be in (0, 1)");
  if (f.pressureMaxIterations < 1) throw SceneError("/fluid/pressure/max_iterations", "must be >= 1");
  if (f.pressureMethod == PressureMethod::Cholmod && g.cellCount() > 200000)
    throw SceneError("/fluid/pressure/method", "cholmod is a direct solver for small grids (at most 200000 cells); use mgpcg");

  if (s.fire) {
    const FireDef& fi = *s.fire;
    positive(fi.flameSpeed, "/fire/flame_speed");
    if (!(fi.densityRatio >= 1)) throw SceneError("/fire/density_ratio", "must be >= 1 (fuel is denser than its products)");
    if (!(fi.ignitionTemperature > f.ambientTemperature))
      throw SceneError("/fire/ignition_temperature", "must exceed /fluid/ambient_temperature");
    if (!(fi.maxTemperature > fi.ignitionTemperature))
      throw SceneError("/fire/max_temperature", "must exceed /fire/ignition_temperature");
    nonNegative(fi.coolingConstant, "/fire/cooling_constant");
    positive(fi.reactionRate, "/fire/reaction_rate");
    nonNegative(fi.sootYield, "/fire/soot_yield");
  }

  for (std::size_t i = 0; i < s.sources.size(); ++i) {
    const SourceDef& src = s.sources[i];
    const std::string p = "/sources/" + std::to_string(i);
    validateShape(src.shape, p + "/shape");
    nonNegative(src.rate, p + "/rate");
    positive(src.temperature, p + "/temperature");
    nonNegative(src.start, p + "/start");
    if (!(src.end > src.start)) throw SceneError(p + "/end", "must be after start");
    if (src.kind == SourceKind::Fuel && !s.fire) throw SceneError(p + "/kind", "a fuel source needs a /fire section");
    if ((src.kind == SourceKind::Liquid || src.kind == SourceKind::Sink) && !s.liquid)
      throw SceneError(p + "/kind", "a liquid source or sink needs a /liquid section");
    if ((src.kind == SourceKind::Smoke || src.kind == SourceKind::Fuel) && s.liquid)
      throw SceneError(p + "/kind", "a scene with a /liquid section has liquid sources and sinks only");
    if (!coversACellCentre(src.shape, g)) throw SceneError(p + "/shape", "lies outside the fluid domain (covers no cell centre)");
  }
  if (s.liquid) {
    const LiquidDef& l = *s.liquid;
    if (s.fire) throw SceneError("/liquid", "a scene has either a liquid or a fire, not both");
    if (l.shape) {
      validateShape(*l.shape, "/liquid/shape");
      if (!coversACellCentre(*l.shape, g)) throw SceneError("/liquid/shape", "lies outside the fluid domain (covers no cell centre)");
    }
    positive(l.density, "/liquid/density");
    positive(l.specificHeat, "/liquid/specific_heat");
    positive(l.temperature, "/liquid/temperature");
    if (l.particlesPerCell < 1 || l.particlesPerCell > 512)
      throw SceneError("/liquid/particles_per_cell", "must be in 1..512");
    if (l.reseedEvery < 1) throw SceneError("/liquid/reseed_every", "must be >= 1");
    if (l.velocity) {
      const PrescribedVelocityDef& v = *l.velocity;
      if (std::abs(v.axis.norm() - 1) > 1e-9) throw SceneError("/liquid/velocity/axis", "must be a unit vector");
      positive(v.period, "/liquid/velocity/period");
      if (!std::isfinite(v.angularVelocity)) throw SceneError("/liquid/velocity/angular_velocity", "must be finite");
    }
    bool melt = false;
    for (const SolidDef& so : s.solids) melt = melt || so.makesLiquid();
    if (!l.shape && s.sources.empty() && !melt)
      throw SceneError("/liquid/shape", "is required when no source or melting solid adds liquid");
  }
  for (std::size_t i = 0; i < s.obstacles.size(); ++i) {
    const std::string p = "/obstacles/" + std::to_string(i);
    validateShape(s.obstacles[i].shape, p + "/shape");
    if (!coversACellCentre(s.obstacles[i].shape, g)) throw SceneError(p + "/shape", "lies outside the fluid domain (covers no cell centre)");
  }
  for (std::size_t i = 0; i < s.solids.size(); ++i) {
    const SolidDef& so = s.solids[i];
    const std::string p = "/solids/" + std::to_string(i);
    checkSolidName(s, so.name, p + "/name", p);
    validateShape(so.shape, p + "/shape");
    Vec3d lo, hi;
    shapeBounds(so.shape, lo, hi);
    if (!lo.allFinite() || !hi.allFinite()) throw SceneError(p + "/shape", "must be bounded (a plane is not a solid)");
    positive(so.latticeSpacing, p + "/lattice_spacing");
    checkMeshBand(so.shape, so.latticeSpacing, p + "/shape");
    if (so.refinementLevels < 0 || so.refinementLevels > 5) throw SceneError(p + "/refinement_levels", "must be in 0..5");
    const double cubes = ((hi - lo) / so.latticeSpacing).array().ceil().prod();
    if (cubes > 4e6) throw SceneError(p + "/lattice_spacing", "too fine for the solid's size (over 4e6 coarse cubes)");
    nonNegative(so.meltRate, p + "/melt_rate");
    nonNegative(so.meltCoefficient, p + "/melt_coefficient");
    nonNegative(so.heatTransferRate, p + "/heat_transfer_rate");
    nonNegative(so.thermalDiffusivity, p + "/thermal_diffusivity");
    nonNegative(so.latentHeat, p + "/latent_heat");
    if (so.latentHeat > 0 && !so.makesLiquid())
      throw SceneError(p + "/latent_heat", "needs a solid that melts into liquid (a melt rate or melt coefficient, melt_into_liquid true)");
    if (so.keep) validateShape(*so.keep, p + "/keep");
    if (so.makesLiquid() && s.liquid && (!s.liquid->particles || s.liquid->velocity))
      throw SceneError(p + "/melt_into_liquid",
                       "needs a liquid with particles and the pressure solve (/liquid/particles true, no /liquid/velocity); "
                       "set it false for a solid that only erodes");
    positive(so.meltTemperature, p + "/melt_temperature");
    positive(so.hotBandTemperature, p + "/hot_band/temperature");
    positive(so.temperature, p + "/temperature");
    const SolidDynamicsDef& d = so.dynamics;
    if (d.kind != SolidMotionKind::Kinematic) {
      const std::string q = p + "/dynamics";
      positive(d.density, q + "/density");
      nonNegative(d.friction, q + "/friction");
      if (d.kind == SolidMotionKind::Deformable) {
        positive(d.youngsModulus, q + "/youngs_modulus");
        if (!(d.poissonRatio >= 0 && d.poissonRatio < 0.5)) throw SceneError(q + "/poisson_ratio", "must be in [0, 0.5)");
        nonNegative(d.massDamping, q + "/mass_damping");
        nonNegative(d.stiffnessDamping, q + "/stiffness_damping");
      }
      if (!(d.restitution >= 0 && d.restitution <= 1)) throw SceneError(q + "/restitution", "must be in [0, 1]");
      if (std::abs(d.rotationAxis.norm() - 1) > 1e-9) throw SceneError(q + "/rotation_axis", "must be a unit vector");
    }
  }
  for (std::size_t i = 0; i < s.shells.size(); ++i) {
    const ShellDef& sh = s.shells[i];
    const std::string p = "/shells/" + std::to_string(i);
    checkSolidName(s, sh.name, p + "/name", p);
    positive(sh.width, p + "/size/0");
    positive(sh.height, p + "/size/1");
    if (std::abs(sh.uAxis.norm() - 1) > 1e-9) throw SceneError(p + "/u_axis", "must be a unit vector");
    if (std::abs(sh.vAxis.norm() - 1) > 1e-9) throw SceneError(p + "/v_axis", "must be a unit vector");
    if (std::abs(sh.uAxis.dot(sh.vAxis)) > 1e-6) throw SceneError(p + "/v_axis", "must be normal to u_axis");
    positive(sh.latticeSpacing, p + "/lattice_spacing");
    if (sh.refinementLevels < 0 || sh.refinementLevels > 6) throw SceneError(p + "/refinement_levels", "must be in 0..6");
    if (sh.width * sh.height / (sh.latticeSpacing * sh.latticeSpacing) > 4e6)
      throw SceneError(p + "/lattice_spacing", "too fine for the sheet's size (over 4e6 coarse squares)");
    nonNegative(sh.burnSpeed, p + "/burn/speed");
    if (sh.keep) validateShape(*sh.keep, p + "/keep");
    nonNegative(sh.burnStart, p + "/burn/start");
    positive(sh.temperature, p + "/temperature");
    if (sh.combustion) {
      const ShellCombustionDef& c = *sh.combustion;
      const std::string q = p + "/combustion";
      nonNegative(c.heatTransferRate, q + "/heat_transfer_rate");
      positive(c.ignitionTemperature, q + "/ignition_temperature");
      positive(c.burnRate, q + "/burn_rate");
      positive(c.yMax, q + "/y_max");
      nonNegative(c.fuelYield, q + "/fuel_yield");
      for (std::size_t k = 0; k < c.ignite.size(); ++k) {
        const std::string r = q + "/ignite/" + std::to_string(k);
        nonNegative(c.ignite[k].time, r + "/time");
        nonNegative(c.ignite[k].radius, r + "/radius");
        if (std::abs(c.ignite[k].point.x()) > 0.5 * sh.width + 1e-9 || std::abs(c.ignite[k].point.y()) > 0.5 * sh.height + 1e-9)
          throw SceneError(r + "/point", "must lie on the sheet (|x| <= width / 2, |y| <= height / 2)");
      }
      if (sh.burnSpeed > 0)
        throw SceneError(p + "/burn/speed", "a shell with combustion burns by its own fire: drop burn or combustion");
    }
    if (sh.cloth) {
      const ClothDef& c = *sh.cloth;
      const std::string q = p + "/cloth";
      positive(c.density, q + "/density");
      positive(c.stretchStiffness, q + "/stretch_stiffness");
      if (!(c.poissonRatio >= 0 && c.poissonRatio < 0.5)) throw SceneError(q + "/poisson_ratio", "must be in [0, 0.5)");
      nonNegative(c.bendingStiffness, q + "/bending_stiffness");
      nonNegative(c.massDamping, q + "/mass_damping");
      nonNegative(c.stiffnessDamping, q + "/stiffness_damping");
      nonNegative(c.friction, q + "/friction");
      positive(c.thickness, q + "/thickness");
      nonNegative(c.pinRadius, q + "/pin_radius");
      for (std::size_t k = 0; k < c.pins.size(); ++k)
        if (std::abs(c.pins[k].x()) > 0.5 * sh.width + 1e-9 || std::abs(c.pins[k].y()) > 0.5 * sh.height + 1e-9)
          throw SceneError(q + "/pins/" + std::to_string(k), "lies outside the sheet (material x, y from its centre)");
    }
  }
  for (std::size_t i = 0; i < s.kinematics.size(); ++i) {
    const KinematicDef& k = s.kinematics[i];
    const std::string p = "/kinematic_objects/" + std::to_string(i);
    validateShape(k.shape, p + "/shape");
    nonNegative(k.friction, p + "/friction");
    for (std::size_t q = 1; q < k.path.size(); ++q)
      if (!(k.path[q].first > k.path[q - 1].first))
        throw SceneError(p + "/path/" + std::to_string(q) + "/time", "keyframe times must increase");
  }
  if (s.output.checkpointEvery < 1) throw SceneError("/output/checkpoint_every", "must be >= 1");
  if (s.output.keepCheckpoints < 0) throw SceneError("/output/keep_checkpoints", "must be >= 0");
  if (s.camera) {
    if (!(s.camera->fov > 0 && s.camera->fov < 180)) throw SceneError("/camera/fov", "must be in (0, 180) degrees");
    if ((s.camera->lookAt - s.camera->position).norm() < 1e-9)
      throw SceneError("/camera/look_at", "must differ from /camera/position (the camera would look nowhere)");
  }
}

std::size_t estimateMemory(const SceneDef& s) {
  const GridShape g = s.fluid.shape();
  const double C = double(g.cellCount());
  const double N = double(g.nx + 1) * (g.ny + 1) * (g.nz + 1);
  const bool fire = s.fire.has_value();
  const bool liquid = s.liquid.has_value();
  // Per cell, in floats (4 bytes), by owner; checked against the peak RSS of a real run by
  // tests/scene/memory_estimate_test.cpp.
  const double scalars = liquid ? 1 /*temperature*/ : 2 /*density, temperature*/;
  const double state = 3 /*u,v,w*/ + scalars + (fire ? 2 : 0) /*phi, Y*/ + (liquid ? 1 : 0) /*phi*/ + 1 /*pressure*/;
  double transient = 1 /*divergence source*/ + 0.25 /*cell kinds, bytes*/;
  // The liquid's level-set workspace (RK stages, cell velocities, reinitialization), the particle
  // correction's phi+ and phi- and reseeding's per-cell counts and offsets, the velocity extrapolation's
  // face phi and masks, and the liquid cell kinds.
  if (liquid) transient += 7.25 + 5 + 3.75 + 0.25;
  // The divergence-free air band (makeAirBandDivergenceFree): the held faces, its cell kinds and velocity
  // potential, and its own MGPCG (as the projection's below; on the band's box, at worst the grid).
  if (liquid) transient += 3 + 0.25 + 1 + 12 + 5.7;
  const double advection = 2 * scalars /*result + MacCormack scratch*/ + (fire ? 3 : 0) +
                           3 /*the departure points shared by the scalars*/;
  // MGPCG: x, r, p, q and the right-hand side and solution in double (12 floats), the float V-cycle
  // vectors and the operator's diagonals over the hierarchy (about 5.7 floats with the 8/7 of the levels).
  const double projection = 12 + 5.7;
  const double snapshot = state + 0.25;                  // the per-frame state copy for the hash and checkpoint
  const double frameOutput = state - 1;                  // the sparse VDB trees of a frame, at worst
  const double perCell = state + transient + advection + projection + snapshot + frameOutput;
  const double nodeWorkspace = 10 * N;                   // node velocity, u*, MacCormack stage, |omega|
  double bytes = 4.0 * (perCell * C + nodeWorkspace);
  // Marker particles: particles_per_cell in a band of 6 cells around the surface, taken as 1.5 times the
  // surface of the liquid's bounding box inside the domain (splashes), or twice the floor for a scene
  // filled by sources; 40 bytes each (18 of arrays, the state copy, reseeding's cell of each particle).
  if (liquid && s.liquid->particles) {
    Vec3d lo = g.origin, hi = g.origin + g.size();
    if (s.liquid->shape) {
      Vec3d a, b;
      shapeBounds(*s.liquid->shape, a, b);
      lo = lo.cwiseMax(a);
      hi = hi.cwiseMin(b);
    } else {
      hi.y() = lo.y();
    }
    const Vec3d e = (hi - lo).cwiseMax(Vec3d::Zero());
    const double area = s.liquid->shape ? 1.5 * 2.0 * (e.x() * e.y() + e.y() * e.z() + e.x() * e.z()) : 2.0 * e.x() * e.z();
    const double bandCells = std::min(C, 6.0 * area / (g.dx * g.dx));
    bytes += 40.0 * s.liquid->particlesPerCell * bandCells;
  }
  // Solids: the material level set in a sparse band of finest lattice points (engine/mesh/material_grid.h)
  // about h0 + 4 units wide on either side of the boundary, 2 (upc + 4) + 10 points thick, 21 bytes a point
  // (58 with the temperature fill and the speed of temperature-driven melting), plus the tile table over
  // the box; and the mesh: about 40 tetrahedra per finest cell area of boundary (measured on the torus),
  // boundary area taken as 0.65 of the bounding box's, and ~550 bytes per tetrahedron for the mesh, its
  // red hierarchy, the mesher's scratch, the previous mesh kept for the node transfer and the embedded
  // surface.
  for (const SolidDef& so : s.solids) {
    Vec3d lo, hi;
    shapeBounds(so.shape, lo, hi);
    const double upc = double(1 << (so.refinementLevels + 1));
    const double unit = so.latticeSpacing / upc;
    const Vec3d e = hi - lo;
    const double area = 0.65 * 2.0 * (e.x() * e.y() + e.y() * e.z() + e.x() * e.z());
    const double bandPoints = area / (unit * unit) * (2.0 * (upc + 4.0) + 10.0);
    const double boxPoints = ((hi - lo).array() / unit + 4.0 * upc + 1.0).prod();
    bytes += bandPoints * (so.meltCoefficient != 0 ? 58.0 : 21.0) + 5.0 * boxPoints / 512.0;
    const double finest = 2.0 * unit;
    // A deformable solid adds its finite-element body and step workspace, ~750 bytes per tetrahedron
    // (rest gradients, rotations, the block matrix and its contribution lists, per-element forces).
    const double perTet = so.dynamics.kind == SolidMotionKind::Deformable ? 1300.0 : 550.0;
    bytes += perTet * 40.0 * area / (finest * finest);
  }
  // Cloth: about 4 triangles per finest lattice square, ~1.5 KB per triangle for the body, the implicit
  // solve and the collision hash and pair lists.
  for (const ShellDef& sh : s.shells) {
    if (!sh.cloth) continue;
    const double finest = sh.latticeSpacing / double(1 << sh.refinementLevels);
    bytes += 1500.0 * 4.0 * sh.width * sh.height / (finest * finest);
  }
  constexpr double kLibraries = 40.0 * 1024 * 1024;      // code and libraries (OpenVDB, HDF5, TBB) resident
  return static_cast<std::size_t>(bytes + kLibraries);
}

}  // namespace mb
