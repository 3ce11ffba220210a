#include "engine/scene/scene_json.h"

#include <nlohmann/json.hpp>

#include "engine/io/mesh_to_levelset.h"
#include "engine/io/vdb_io.h"

#include <cmath>
#include <fstream>
#include <limits>
#include <memory>
#include <set>
#include <sstream>

namespace mb {

using json = nlohmann::json;

namespace {

// A JSON object being read: remembers its path and which keys were consumed, so that leftovers
// (unknown keys, usually typos) are reported instead of silently ignored.
class Reader {
 public:
  Reader(const json& j, std::string path) : j_(j), path_(std::move(path)) {
    if (!j_.is_object()) throw SceneError(path_.empty() ? "/" : path_, "expected an object");
  }
  ~Reader() noexcept(false) = default;

  bool has(const char* key) { return j_.contains(key); }
  std::string at(const char* key) const { return path_ + "/" + key; }

  const json* find(const char* key) {
    seen_.insert(key);
    auto it = j_.find(key);
    return it == j_.end() ? nullptr : &*it;
  }
  void number(const char* key, double& out) {
    if (const json* v = find(key)) {
      if (!v->is_number()) throw SceneError(at(key), "expected a number, got " + typeName(*v));
      out = v->get<double>();
      if (!std::isfinite(out)) throw SceneError(at(key), "must be finite");
    }
  }
  void integer(const char* key, int& out) {
    if (const json* v = find(key)) {
      if (!v->is_number_integer()) throw SceneError(at(key), "expected an integer, got " + typeName(*v));
      const auto x = v->get<long long>();
      if (x < -(1LL << 30) || x > (1LL << 30)) throw SceneError(at(key), "integer out of range");
      out = static_cast<int>(x);
    }
  }
  void boolean(const char* key, bool& out) {
    if (const json* v = find(key)) {
      if (!v->is_boolean()) throw SceneError(at(key), "expected true or false, got " + typeName(*v));
      out = v->get<bool>();
    }
  }
  void string(const char* key, std::string& out) {
    if (const json* v = find(key)) {
      if (!v->is_string()) throw SceneError(at(key), "expected a string, got " + typeName(*v));
      out = v->get<std::string>();
    }
  }
  void vec3(const char* key, Vec3d& out) {
    if (const json* v = find(key)) {
      if (!v->is_array() || v->size() != 3) throw SceneError(at(key), "expected an array of 3 numbers");
      for (int d = 0; d < 3; ++d) {
        if (!(*v)[d].is_number()) throw SceneError(at(key) + "/" + std::to_string(d), "expected a number");
        out[d] = (*v)[d].get<double>();
        if (!std::isfinite(out[d])) throw SceneError(at(key) + "/" + std::to_string(d), "must be finite");
      }
    }
  }
  template <class E>
  void choice(const char* key, E& out, std::initializer_list<std::pair<const char*, E>> options) {
    if (const json* v = find(key)) {
      std::string expected;
      for (auto& [name, val] : options) {
        if (v->is_string() && v->get<std::string>() == name) { out = val; return; }
        expected += std::string(expected.empty() ? "" : ", ") + "\"" + name + "\"";
      }
      throw SceneError(at(key), "expected one of " + expected + ", got " + v->dump());
    }
  }
  /// Throws for the first key that was never asked for.
  void finish() const {
    for (auto it = j_.begin(); it != j_.end(); ++it)
      if (!seen_.count(it.key())) throw SceneError(path_ + "/" + it.key(), "unknown key");
  }
  static std::string typeName(const json& v) { return v.type_name(); }

 private:
  const json& j_;
  std::string path_;
  std::set<std::string> seen_;
};

// Relative mesh files are found next to the scene file being loaded (set by loadScene).
thread_local std::filesystem::path gSceneDir;

// {"type": "mesh", "file": OBJ, "voxel_size": m, "band": cells, "scale": s, "center": translation}: the
// closed mesh's signed distance on a grid around it (OpenVDB's mesh-to-level-set), built here, once.
std::shared_ptr<const ShapeMesh> readMeshShape(Reader& r, const std::string& path) {
  auto m = std::make_shared<ShapeMesh>();
  std::string file;
  r.string("file", file);
  if (file.empty()) throw SceneError(path + "/file", "missing: the OBJ file of the mesh");
  r.number("scale", m->scale);
  r.number("voxel_size", m->voxelSize);
  m->band = 4;
  r.integer("band", m->band);
  if (!(m->scale > 0)) throw SceneError(path + "/scale", "must be positive");
  if (!(m->voxelSize > 0)) throw SceneError(path + "/voxel_size", "missing or not positive: the spacing of the mesh's distance grid (m)");
  if (m->voxelSize < kVdbMinVoxelSize)
    throw SceneError(path + "/voxel_size", "under " + std::to_string(kVdbMinVoxelSize) + " m, the smallest voxel OpenVDB meshes at");
  if (m->band < 1 || m->band > 64) throw SceneError(path + "/band", "must be in 1..64");
  std::filesystem::path f(file);
  if (f.is_relative()) f = gSceneDir / f;
  m->file = std::filesystem::absolute(f).lexically_normal().string();
  TriangleMesh mesh;
  try {
    mesh = readObj(m->file);
  } catch (const IoError& e) {
    throw SceneError(path + "/file", e.what());
  }
  if (mesh.triangles.empty()) throw SceneError(path + "/file", "has no triangles: " + m->file);
  m->lo = Vec3d::Constant(std::numeric_limits<double>::infinity());
  m->hi = -m->lo;
  for (Vec3f& v : mesh.vertices) {
    v *= float(m->scale);
    m->lo = m->lo.cwiseMin(v.cast<double>());
    m->hi = m->hi.cwiseMax(v.cast<double>());
  }
  const double dx = m->voxelSize;
  const int pad = m->band + 2;
  m->grid.dx = dx;
  m->grid.origin = m->lo - Vec3d::Constant(pad * dx);
  const Vec3d cells = ((m->hi - m->lo) / dx).array().ceil() + 2.0 * pad;
  if (cells.prod() > 1.5e8) throw SceneError(path + "/voxel_size", "too fine for the mesh's size (over 1.5e8 cells)");
  m->grid.nx = int(cells.x());
  m->grid.ny = int(cells.y());
  m->grid.nz = int(cells.z());
  try {
    meshToLevelSet(mesh, m->grid, m->band, m->phi);
  } catch (const std::exception& e) {
    throw SceneError(path + "/file", e.what());
  }
  return m;
}

// Scales a non-zero vector to unit length, leaving one already unit to within rounding untouched: a second
// normalization can move the last bit, and the resolved scene (which a resumed bake is rebuilt from) must
// parse back to itself.
void normalizeStable(Vec3d& a) {
  const double n = a.norm();
  if (std::abs(n - 1.0) > 8 * std::numeric_limits<double>::epsilon()) a /= n;
}

ShapeDef readShape(const json& j, const std::string& path) {
  Reader r(j, path);
  ShapeDef s;
  std::string type;
  r.string("type", type);
  if (!r.has("type")) throw SceneError(r.at("type"), "missing: sphere, box, cylinder, torus, plane, mesh, union, intersection or difference");
  static const std::pair<const char*, ShapeKind> kinds[] = {
      {"sphere", ShapeKind::Sphere}, {"box", ShapeKind::Box}, {"cylinder", ShapeKind::Cylinder},
      {"torus", ShapeKind::Torus}, {"plane", ShapeKind::Plane}, {"union", ShapeKind::Union},
      {"intersection", ShapeKind::Intersection}, {"difference", ShapeKind::Difference}, {"mesh", ShapeKind::Mesh}};
  bool found = false;
  for (auto& [n, k] : kinds)
    if (type == n) { s.kind = k; found = true; }
  if (!found) throw SceneError(r.at("type"), "unknown shape type \"" + type + "\"");
  switch (s.kind) {
    case ShapeKind::Sphere: r.vec3("center", s.center); r.number("radius", s.radius); break;
    case ShapeKind::Box: {
      r.vec3("center", s.center);
      Vec3d size = 2.0 * s.halfExtents;
      r.vec3("size", size);
      s.halfExtents = 0.5 * size;
      break;
    }
    case ShapeKind::Cylinder: {
      r.vec3("center", s.center); r.vec3("axis", s.axis); r.number("radius", s.radius);
      double h = 2.0 * s.halfHeight; r.number("height", h); s.halfHeight = 0.5 * h;
      break;
    }
    case ShapeKind::Torus:
      r.vec3("center", s.center); r.vec3("axis", s.axis); r.number("radius", s.radius);
      r.number("minor_radius", s.minorRadius);
      break;
    case ShapeKind::Plane: r.vec3("point", s.center); r.vec3("normal", s.axis); break;
    case ShapeKind::Mesh: s.mesh = readMeshShape(r, path); r.vec3("center", s.center); break;
    default: {
      const json* c = r.find("children");
      if (!c || !c->is_array() || c->empty()) throw SceneError(r.at("children"), "expected a non-empty array of shapes");
      for (std::size_t i = 0; i < c->size(); ++i) s.children.push_back(readShape((*c)[i], r.at("children") + "/" + std::to_string(i)));
    }
  }
  r.finish();
  if (s.kind == ShapeKind::Cylinder || s.kind == ShapeKind::Torus || s.kind == ShapeKind::Plane) {
    if (!(s.axis.norm() > 0)) throw SceneError(path + (s.kind == ShapeKind::Plane ? "/normal" : "/axis"), "must be a non-zero vector");
    normalizeStable(s.axis);
  }
  return s;
}

json shapeToJson(const ShapeDef& s) {
  json j;
  j["type"] = shapeKindName(s.kind);
  auto v = [](const Vec3d& x) { return json::array({x.x(), x.y(), x.z()}); };
  switch (s.kind) {
    case ShapeKind::Sphere: j["center"] = v(s.center); j["radius"] = s.radius; break;
    case ShapeKind::Box: j["center"] = v(s.center); j["size"] = v(2.0 * s.halfExtents); break;
    case ShapeKind::Cylinder:
      j["center"] = v(s.center); j["axis"] = v(s.axis); j["radius"] = s.radius; j["height"] = 2.0 * s.halfHeight; break;
    case ShapeKind::Torus:
      j["center"] = v(s.center); j["axis"] = v(s.axis); j["radius"] = s.radius; j["minor_radius"] = s.minorRadius; break;
    case ShapeKind::Plane: j["point"] = v(s.center); j["normal"] = v(s.axis); break;
    case ShapeKind::Mesh:
      j["file"] = s.mesh ? s.mesh->file : "";
      j["scale"] = s.mesh ? s.mesh->scale : 1.0;
      j["voxel_size"] = s.mesh ? s.mesh->voxelSize : 0.0;
      j["band"] = s.mesh ? s.mesh->band : 0;
      j["center"] = v(s.center);
      break;
    default:
      j["children"] = json::array();
      for (const auto& c : s.children) j["children"].push_back(shapeToJson(c));
  }
  return j;
}


void readFluid(const json& j, FluidDef& f) {
  Reader r(j, "/fluid");
  r.vec3("origin", f.origin);
  r.vec3("size", f.size);
  r.integer("resolution", f.resolution);
  if (const json* b = r.find("boundary")) {
    Reader rb(*b, "/fluid/boundary");
    for (int s = 0; s < 6; ++s)
      rb.choice(kSideNames[s], f.boundary[s], {{"wall", BoundaryKind::Wall}, {"open", BoundaryKind::Open}});
    rb.finish();
  }
  r.vec3("gravity", f.gravity);
  r.number("ambient_temperature", f.ambientTemperature);
  r.number("density", f.density);
  r.number("specific_heat", f.specificHeat);
  r.number("buoyancy_density", f.buoyancyDensity);
  r.number("buoyancy_temperature", f.buoyancyTemperature);
  r.number("vorticity", f.vorticity);
  r.number("temperature_cooling", f.temperatureCooling);
  r.number("density_decay", f.densityDecay);
  r.choice("advection", f.advection,
           {{"semi_lagrangian", AdvectionKind::SemiLagrangian}, {"maccormack", AdvectionKind::MacCormack}});
  if (const json* p = r.find("pressure")) {
    Reader rp(*p, "/fluid/pressure");
    rp.choice("method", f.pressureMethod, {{"mgpcg", PressureMethod::MGPCG}, {"cholmod", PressureMethod::Cholmod}});
    rp.number("tolerance", f.pressureTolerance);
    rp.integer("max_iterations", f.pressureMaxIterations);
    rp.choice("unconverged", f.pressureUnconverged, {{"warn", UnconvergedPolicy::Warn}, {"error", UnconvergedPolicy::Error}});
    rp.finish();
  }
  r.finish();
}

void readFire(const json& j, FireDef& f) {
  Reader r(j, "/fire");
  r.number("flame_speed", f.flameSpeed);
  r.number("density_ratio", f.densityRatio);
  r.number("ignition_temperature", f.ignitionTemperature);
  r.number("max_temperature", f.maxTemperature);
  r.number("cooling_constant", f.coolingConstant);
  r.number("reaction_rate", f.reactionRate);
  r.number("soot_yield", f.sootYield);
  r.finish();
}

SourceDef readSource(const json& j, const std::string& path) {
  Reader r(j, path);
  SourceDef s;
  r.string("name", s.name);
  r.choice("kind", s.kind, {{"smoke", SourceKind::Smoke}, {"fuel", SourceKind::Fuel}, {"liquid", SourceKind::Liquid},
                            {"sink", SourceKind::Sink}});
  const json* shape = r.find("shape");
  if (!shape) throw SceneError(r.at("shape"), "missing: every source needs a shape");
  s.shape = readShape(*shape, r.at("shape"));
  r.number("rate", s.rate);
  r.vec3("velocity", s.velocity);
  r.number("temperature", s.temperature);
  r.number("start", s.start);
  if (const json* e = r.find("end")) {
    if (e->is_null()) s.end = std::numeric_limits<double>::infinity();
    else if (e->is_number()) s.end = e->get<double>();
    else throw SceneError(r.at("end"), "expected a number or null (never ends)");
  }
  r.finish();
  return s;
}

constexpr std::pair<const char*, PrescribedFlow> kFlows[] = {
    {"rotation", PrescribedFlow::Rotation}, {"single_vortex", PrescribedFlow::SingleVortex},
    {"deformation", PrescribedFlow::Deformation}};

void readLiquid(const json& j, LiquidDef& l) {
  Reader r(j, "/liquid");
  if (const json* sh = r.find("shape")) l.shape = readShape(*sh, "/liquid/shape");
  r.number("density", l.density);
  r.number("temperature", l.temperature);
  r.number("specific_heat", l.specificHeat);
  r.boolean("particles", l.particles);
  r.integer("particles_per_cell", l.particlesPerCell);
  r.integer("reseed_every", l.reseedEvery);
  if (const json* v = r.find("velocity")) {
    Reader rv(*v, "/liquid/velocity");
    PrescribedVelocityDef& p = l.velocity.emplace();
    if (!rv.has("flow")) throw SceneError("/liquid/velocity/flow", "missing: one of \"rotation\", \"single_vortex\", \"deformation\"");
    rv.choice("flow", p.flow, {kFlows[0], kFlows[1], kFlows[2]});
    rv.vec3("center", p.center);
    rv.vec3("axis", p.axis);
    if (p.axis.norm() > 0) normalizeStable(p.axis);
    rv.number("angular_velocity", p.angularVelocity);
    rv.number("period", p.period);
    rv.finish();
  }
  if (const json* vc = r.find("volume_control")) {
    Reader rc(*vc, "/liquid/volume_control");
    LiquidVolumeControlDef& c = l.volumeControl;
    rc.boolean("enabled", c.enabled);
    rc.number("proportional_gain", c.proportionalGain);
    rc.number("integral_gain", c.integralGain);
    rc.boolean("count_spray", c.countSpray);
    rc.finish();
    // The gains are rates (1/s, 1/s^2): negative ones would amplify the error; the controller acts through
    // the pressure solve, which a prescribed velocity replaces.
    if (!(std::isfinite(c.proportionalGain) && c.proportionalGain >= 0))
      throw SceneError("/liquid/volume_control/proportional_gain", "must be a finite number >= 0 (1/s)");
    if (!(std::isfinite(c.integralGain) && c.integralGain >= 0))
      throw SceneError("/liquid/volume_control/integral_gain", "must be a finite number >= 0 (1/s^2)");
    if (c.enabled && l.velocity)
      throw SceneError("/liquid/volume_control/enabled", "needs the pressure solve: not with a prescribed /liquid/velocity");
  }
  r.finish();
}

const char* sourceKindName(SourceKind k) {
  switch (k) {
    case SourceKind::Smoke: return "smoke";
    case SourceKind::Fuel: return "fuel";
    case SourceKind::Liquid: return "liquid";
    default: return "sink";
  }
}

// A solid's "dynamics" object: {"kind": "deformable" | "rigid" | "kinematic", material, initial motion}.
void readSolidDynamics(const json& j, const std::string& path, SolidDynamicsDef& d) {
  Reader r(j, path);
  if (!r.has("kind")) throw SceneError(path + "/kind", "missing: \"deformable\", \"rigid\" or \"kinematic\"");
  r.choice("kind", d.kind, {{"kinematic", SolidMotionKind::Kinematic}, {"deformable", SolidMotionKind::Deformable},
                            {"rigid", SolidMotionKind::Rigid}});
  r.number("density", d.density);
  r.number("youngs_modulus", d.youngsModulus);
  r.number("poisson_ratio", d.poissonRatio);
  r.number("mass_damping", d.massDamping);
  r.number("stiffness_damping", d.stiffnessDamping);
  r.number("friction", d.friction);
  r.number("restitution", d.restitution);
  r.vec3("velocity", d.velocity);
  r.vec3("angular_velocity", d.angularVelocity);
  r.vec3("rotation_axis", d.rotationAxis);
  r.number("rotation_degrees", d.rotationDegrees);
  if (!(d.rotationAxis.norm() > 0)) throw SceneError(path + "/rotation_axis", "must be a non-zero vector");
  normalizeStable(d.rotationAxis);
  r.finish();
}

// A shell's "cloth" object; pins are material (x, y) points from the sheet's centre.
void readCloth(const json& j, const std::string& path, ClothDef& c) {
  Reader r(j, path);
  r.number("density", c.density);
  r.number("stretch_stiffness", c.stretchStiffness);
  r.number("poisson_ratio", c.poissonRatio);
  r.number("bending_stiffness", c.bendingStiffness);
  r.number("mass_damping", c.massDamping);
  r.number("stiffness_damping", c.stiffnessDamping);
  r.number("friction", c.friction);
  r.number("thickness", c.thickness);
  r.boolean("self_collision", c.selfCollision);
  r.number("pin_radius", c.pinRadius);
  if (const json* pins = r.find("pins")) {
    if (!pins->is_array()) throw SceneError(path + "/pins", "expected an array of [x, y] material points");
    for (std::size_t i = 0; i < pins->size(); ++i) {
      const json& q = (*pins)[i];
      if (!q.is_array() || q.size() != 2 || !q[0].is_number() || !q[1].is_number())
        throw SceneError(path + "/pins/" + std::to_string(i), "expected an array of 2 numbers (material x, y from the centre)");
      c.pins.emplace_back(q[0].get<double>(), q[1].get<double>(), 0.0);
      if (!c.pins.back().allFinite()) throw SceneError(path + "/pins/" + std::to_string(i), "must be finite");
    }
  }
  r.finish();
}

// A shell's fire (paper section IX): its ignition model and the points lit at a time.
void readCombustion(const json& j, const std::string& path, ShellCombustionDef& c) {
  Reader r(j, path);
  r.number("heat_transfer_rate", c.heatTransferRate);
  r.number("ignition_temperature", c.ignitionTemperature);
  r.number("burn_rate", c.burnRate);
  r.number("y_max", c.yMax);
  r.number("fuel_yield", c.fuelYield);
  if (const json* a = r.find("ignite")) {
    if (!a->is_array()) throw SceneError(path + "/ignite", "expected an array of {point, time, radius}");
    for (std::size_t i = 0; i < a->size(); ++i) {
      const std::string q = path + "/ignite/" + std::to_string(i);
      Reader ri((*a)[i], q);
      ShellCombustionDef::Ignition ig;
      const json* pt = ri.find("point");
      if (!pt) throw SceneError(q + "/point", "missing");
      if (!pt->is_array() || pt->size() != 2 || !(*pt)[0].is_number() || !(*pt)[1].is_number())
        throw SceneError(q + "/point", "expected an array of 2 numbers (material x, y from the centre)");
      ig.point = Vec3d((*pt)[0].get<double>(), (*pt)[1].get<double>(), 0);
      if (!ig.point.allFinite()) throw SceneError(q + "/point", "must be finite");
      ri.number("time", ig.time);
      ri.number("radius", ig.radius);
      ri.finish();
      c.ignite.push_back(ig);
    }
  }
  r.finish();
}

const char* motionKindName(SolidMotionKind k) {
  switch (k) {
    case SolidMotionKind::Deformable: return "deformable";
    case SolidMotionKind::Rigid: return "rigid";
    default: return "kinematic";
  }
}

}  // namespace

SceneDef parseScene(const std::string& text) {
  json j;
  // Where the parser is, as a JSON pointer, so an error it raises mid-value can name the field: one frame
  // per open object (its current key) or array (the index of the element being read).
  struct Frame {
    bool array = false;
    std::size_t index = 0;
    std::string key;
  };
  std::vector<Frame> at;
  auto pointer = [&] {
    std::string out;
    for (const Frame& f : at) {
      if (!f.array && f.key.empty()) break;  // between two members of this object
      out += "/" + (f.array ? std::to_string(f.index) : f.key);
    }
    return out;
  };
  auto elementDone = [&] {
    if (at.empty()) return;
    if (at.back().array) ++at.back().index;
    else at.back().key.clear();
  };
  const json::parser_callback_t track = [&](int, json::parse_event_t event, json& parsed) {
    switch (event) {
      case json::parse_event_t::object_start: at.push_back(Frame{}); break;
      case json::parse_event_t::array_start: at.push_back(Frame{true, 0, {}}); break;
      case json::parse_event_t::key: at.back().key = parsed.get<std::string>(); break;
      case json::parse_event_t::object_end:
      case json::parse_event_t::array_end:
        at.pop_back();
        elementDone();
        break;
      case json::parse_event_t::value: elementDone(); break;
    }
    return true;
  };
  try {
    j = json::parse(text, track);
  } catch (const json::parse_error& e) {
    throw SceneError(pointer(), std::string("malformed JSON: ") + e.what());
  } catch (const json::out_of_range& e) {
    // nlohmann reports a number beyond a double's range (1e999) this way, while parsing.
    throw SceneError(pointer(), std::string("a number is too large for a double: ") + e.what());
  }
  SceneDef s;
  Reader r(j, "");
  r.string("name", s.name);
  r.number("fps", s.fps);
  r.integer("frames", s.frames);
  r.number("cfl", s.cfl);
  r.number("max_dt", s.maxDt);
  if (const json* f = r.find("fluid")) readFluid(*f, s.fluid);

  if (const json* f = r.find("fire")) { s.fire.emplace(); readFire(*f, *s.fire); }
  if (const json* l = r.find("liquid")) { s.liquid.emplace(); readLiquid(*l, *s.liquid); }
  if (const json* a = r.find("sources")) {
    if (!a->is_array()) throw SceneError("/sources", "expected an array");
    for (std::size_t i = 0; i < a->size(); ++i) s.sources.push_back(readSource((*a)[i], "/sources/" + std::to_string(i)));
  }
  if (const json* a = r.find("obstacles")) {
    if (!a->is_array()) throw SceneError("/obstacles", "expected an array");
    for (std::size_t i = 0; i < a->size(); ++i) {
      const std::string p = "/obstacles/" + std::to_string(i);
      Reader ro((*a)[i], p);
      ObstacleDef o;
      ro.string("name", o.name);
      const json* shape = ro.find("shape");
      if (!shape) throw SceneError(p + "/shape", "missing: every obstacle needs a shape");
      o.shape = readShape(*shape, p + "/shape");
      ro.finish();
      s.obstacles.push_back(std::move(o));
    }
  }
  if (const json* a = r.find("solids")) {
    if (!a->is_array()) throw SceneError("/solids", "expected an array");
    for (std::size_t i = 0; i < a->size(); ++i) {
      const std::string p = "/solids/" + std::to_string(i);
      Reader rs((*a)[i], p);
      SolidDef so;
      rs.string("name", so.name);
      const json* shape = rs.find("shape");
      if (!shape) throw SceneError(p + "/shape", "missing: every solid needs a shape");
      so.shape = readShape(*shape, p + "/shape");
      rs.number("lattice_spacing", so.latticeSpacing);
      rs.integer("refinement_levels", so.refinementLevels);
      rs.number("melt_rate", so.meltRate);
      rs.number("temperature", so.temperature);
      rs.number("melt_coefficient", so.meltCoefficient);
      rs.number("melt_temperature", so.meltTemperature);
      rs.boolean("melt_into_liquid", so.meltIntoLiquid);
      rs.number("heat_transfer_rate", so.heatTransferRate);
      rs.number("thermal_diffusivity", so.thermalDiffusivity);
      rs.number("latent_heat", so.latentHeat);
      if (const json* k = rs.find("keep")) so.keep = readShape(*k, p + "/keep");
      if (const json* d = rs.find("dynamics")) readSolidDynamics(*d, p + "/dynamics", so.dynamics);
      if (const json* hb = rs.find("hot_band")) {
        Reader rh(*hb, p + "/hot_band");
        rh.number("height", so.hotBandHeight);
        rh.number("temperature", so.hotBandTemperature);
        if (!rh.has("height")) throw SceneError(p + "/hot_band/height", "missing");
        rh.finish();
      }
      rs.finish();
      s.solids.push_back(std::move(so));
    }
  }
  if (const json* a = r.find("shells")) {
    if (!a->is_array()) throw SceneError("/shells", "expected an array");
    for (std::size_t i = 0; i < a->size(); ++i) {
      const std::string p = "/shells/" + std::to_string(i);
      Reader rs((*a)[i], p);
      ShellDef sh;
      rs.string("name", sh.name);
      if (const json* sz = rs.find("size")) {
        if (!sz->is_array() || sz->size() != 2 || !(*sz)[0].is_number() || !(*sz)[1].is_number())
          throw SceneError(p + "/size", "expected an array of 2 numbers (width, height)");
        sh.width = (*sz)[0].get<double>();
        sh.height = (*sz)[1].get<double>();
      }
      rs.vec3("center", sh.center);
      rs.vec3("u_axis", sh.uAxis);
      rs.vec3("v_axis", sh.vAxis);
      if (sh.uAxis.norm() > 0) normalizeStable(sh.uAxis);
      if (sh.vAxis.norm() > 0) normalizeStable(sh.vAxis);
      rs.number("lattice_spacing", sh.latticeSpacing);
      rs.integer("refinement_levels", sh.refinementLevels);
      rs.number("temperature", sh.temperature);
      if (const json* k = rs.find("keep")) sh.keep = readShape(*k, p + "/keep");
      if (const json* c = rs.find("cloth")) { sh.cloth.emplace(); readCloth(*c, p + "/cloth", *sh.cloth); }
      if (const json* c = rs.find("combustion")) {
        sh.combustion.emplace();
        readCombustion(*c, p + "/combustion", *sh.combustion);
      }
      if (const json* b = rs.find("burn")) {
        Reader rb(*b, p + "/burn");
        if (const json* pt = rb.find("point")) {
          if (!pt->is_array() || pt->size() != 2 || !(*pt)[0].is_number() || !(*pt)[1].is_number())
            throw SceneError(p + "/burn/point", "expected an array of 2 numbers (material x, y from the centre)");
          sh.burnPoint = Vec3d((*pt)[0].get<double>(), (*pt)[1].get<double>(), 0);
        }
        rb.number("speed", sh.burnSpeed);
        rb.number("start", sh.burnStart);
        rb.finish();
      }
      rs.finish();
      s.shells.push_back(std::move(sh));
    }
  }
  if (const json* a = r.find("kinematic_objects")) {
    if (!a->is_array()) throw SceneError("/kinematic_objects", "expected an array");
    for (std::size_t i = 0; i < a->size(); ++i) {
      const std::string p = "/kinematic_objects/" + std::to_string(i);
      Reader rk((*a)[i], p);
      KinematicDef k;
      rk.string("name", k.name);
      const json* shape = rk.find("shape");
      if (!shape) throw SceneError(p + "/shape", "missing: every kinematic object needs a shape");
      k.shape = readShape(*shape, p + "/shape");
      rk.number("friction", k.friction);
      if (const json* path = rk.find("path")) {
        if (!path->is_array()) throw SceneError(p + "/path", "expected an array of {time, offset}");
        for (std::size_t q = 0; q < path->size(); ++q) {
          Reader rp((*path)[q], p + "/path/" + std::to_string(q));
          double t = 0;
          Vec3d off = Vec3d::Zero();
          if (!rp.has("time")) throw SceneError(p + "/path/" + std::to_string(q) + "/time", "missing");
          rp.number("time", t);
          rp.vec3("offset", off);
          rp.finish();
          k.path.emplace_back(t, off);
        }
      }
      rk.finish();
      s.kinematics.push_back(std::move(k));
    }
  }
  r.choice("coupling", s.coupling,
           {{"none", CouplingKind::None}, {"one_way", CouplingKind::OneWay}, {"two_way", CouplingKind::TwoWay}});
  s.coupling = resolvedCoupling(s);
  s.liquid = resolvedLiquid(s);
  s.fire = resolvedFire(s);
  {
    std::string uold = s.couplingPredictVelocity ? "predicted" : "effective";
    r.string("coupling_u_old", uold);
    if (uold != "predicted" && uold != "effective")
      throw SceneError("/coupling_u_old", "expected one of \"predicted\", \"effective\", got \"" + uold + "\"");
    s.couplingPredictVelocity = uold == "predicted";
  }
  {
    std::string rigid = s.couplingRigidVariational ? "rigid" : "fluid";
    r.string("coupling_rigid_solve", rigid);
    if (rigid != "rigid" && rigid != "fluid")
      throw SceneError("/coupling_rigid_solve", "expected one of \"rigid\", \"fluid\", got \"" + rigid + "\"");
    s.couplingRigidVariational = rigid == "rigid";
  }
  if (const json* o = r.find("output")) {
    Reader ro(*o, "/output");
    ro.boolean("vdb", s.output.vdb);
    ro.integer("checkpoint_every", s.output.checkpointEvery);
    ro.integer("keep_checkpoints", s.output.keepCheckpoints);
    ro.finish();
  }
  if (const json* c = r.find("camera")) {
    Reader rc(*c, "/camera");
    CameraDef cam;
    if (!rc.has("position")) throw SceneError("/camera/position", "missing: where the camera is (m)");
    if (!rc.has("look_at")) throw SceneError("/camera/look_at", "missing: the point the camera looks at (m)");
    rc.vec3("position", cam.position);
    rc.vec3("look_at", cam.lookAt);
    rc.number("fov", cam.fov);
    rc.finish();
    s.camera = cam;
  }
  r.finish();
  validate(s);
  return s;
}

SceneDef loadScene(const std::filesystem::path& file) {
  std::error_code ec;
  if (std::filesystem::is_directory(file, ec)) throw SceneError("", file.string() + " is a directory, not a scene file");
  std::ifstream in(file, std::ios::binary);
  if (!in) throw SceneError("", "cannot read scene file " + file.string());
  std::stringstream ss;
  ss << in.rdbuf();
  struct DirGuard {
    std::filesystem::path saved = gSceneDir;
    ~DirGuard() { gSceneDir = saved; }
  } guard;
  gSceneDir = file.parent_path();
  return parseScene(ss.str());
}

std::string sceneToJson(const SceneDef& s) {
  auto v = [](const Vec3d& x) { return json::array({x.x(), x.y(), x.z()}); };
  json j;
  j["name"] = s.name;
  j["fps"] = s.fps;
  j["frames"] = s.frames;
  j["cfl"] = s.cfl;
  j["max_dt"] = s.maxDt;
  const CouplingKind ck = resolvedCoupling(s);
  j["coupling"] = ck == CouplingKind::None ? "none" : ck == CouplingKind::OneWay ? "one_way" : "two_way";
  j["coupling_u_old"] = s.couplingPredictVelocity ? "predicted" : "effective";
  j["coupling_rigid_solve"] = s.couplingRigidVariational ? "rigid" : "fluid";
  const FluidDef& f = s.fluid;
  json fl;
  fl["origin"] = v(f.origin);
  fl["size"] = v(f.size);
  fl["resolution"] = f.resolution;
  json b;
  for (int k = 0; k < 6; ++k) b[kSideNames[k]] = f.boundary[k] == BoundaryKind::Wall ? "wall" : "open";
  fl["boundary"] = b;
  fl["gravity"] = v(f.gravity);
  fl["ambient_temperature"] = f.ambientTemperature;
  fl["density"] = f.density;
  fl["specific_heat"] = f.specificHeat;
  fl["buoyancy_density"] = f.buoyancyDensity;
  fl["buoyancy_temperature"] = f.buoyancyTemperature;
  fl["vorticity"] = f.vorticity;
  fl["temperature_cooling"] = f.temperatureCooling;
  fl["density_decay"] = f.densityDecay;
  fl["advection"] = f.advection == AdvectionKind::MacCormack ? "maccormack" : "semi_lagrangian";
  fl["pressure"] = {{"method", f.pressureMethod == PressureMethod::MGPCG ? "mgpcg" : "cholmod"},
                    {"tolerance", f.pressureTolerance},
                    {"max_iterations", f.pressureMaxIterations},
                    {"unconverged", f.pressureUnconverged == UnconvergedPolicy::Error ? "error" : "warn"}};
  j["fluid"] = fl;
  if (s.fire) {
    const FireDef& fi = *s.fire;
    j["fire"] = {{"flame_speed", fi.flameSpeed}, {"density_ratio", fi.densityRatio},
                 {"ignition_temperature", fi.ignitionTemperature}, {"max_temperature", fi.maxTemperature},
                 {"cooling_constant", fi.coolingConstant}, {"reaction_rate", fi.reactionRate},
                 {"soot_yield", fi.sootYield}};
  }
  if (s.liquid) {
    const LiquidDef& l = *s.liquid;
    json jl = {{"density", l.density}, {"temperature", l.temperature}, {"specific_heat", l.specificHeat},
               {"particles", l.particles},
               {"particles_per_cell", l.particlesPerCell}, {"reseed_every", l.reseedEvery}};
    jl["volume_control"] = {{"enabled", l.volumeControl.enabled},
                            {"proportional_gain", l.volumeControl.proportionalGain},
                            {"integral_gain", l.volumeControl.integralGain},
                            {"count_spray", l.volumeControl.countSpray}};
    if (l.shape) jl["shape"] = shapeToJson(*l.shape);
    if (l.velocity) {
      const PrescribedVelocityDef& p = *l.velocity;
      const char* flow = "rotation";
      for (const auto& [name, k] : kFlows)
        if (k == p.flow) flow = name;
      jl["velocity"] = {{"flow", flow}, {"center", v(p.center)}, {"axis", v(p.axis)},
                        {"angular_velocity", p.angularVelocity}, {"period", p.period}};
    }
    j["liquid"] = jl;
  }
  j["sources"] = json::array();
  for (const auto& src : s.sources) {
    json js = {{"name", src.name}, {"kind", sourceKindName(src.kind)},
               {"shape", shapeToJson(src.shape)}, {"rate", src.rate}, {"velocity", v(src.velocity)},
               {"temperature", src.temperature}, {"start", src.start}};
    js["end"] = std::isfinite(src.end) ? json(src.end) : json(nullptr);
    j["sources"].push_back(js);
  }
  j["obstacles"] = json::array();
  for (const auto& o : s.obstacles) j["obstacles"].push_back({{"name", o.name}, {"shape", shapeToJson(o.shape)}});
  j["solids"] = json::array();
  for (const auto& so : s.solids)
    j["solids"].push_back({{"name", so.name}, {"shape", shapeToJson(so.shape)}, {"lattice_spacing", so.latticeSpacing},
                           {"refinement_levels", so.refinementLevels}, {"melt_rate", so.meltRate},
                           {"temperature", so.temperature}, {"melt_coefficient", so.meltCoefficient},
                           {"melt_temperature", so.meltTemperature}, {"melt_into_liquid", so.meltIntoLiquid},
                           {"heat_transfer_rate", so.heatTransferRate}, {"thermal_diffusivity", so.thermalDiffusivity},
                           {"latent_heat", so.latentHeat}});
  for (std::size_t i = 0; i < s.solids.size(); ++i)
    if (s.solids[i].keep) j["solids"][i]["keep"] = shapeToJson(*s.solids[i].keep);
  for (std::size_t i = 0; i < s.solids.size(); ++i) {
    const SolidDynamicsDef& d = s.solids[i].dynamics;
    j["solids"][i]["dynamics"] = {{"kind", motionKindName(d.kind)}, {"density", d.density},
                                  {"youngs_modulus", d.youngsModulus}, {"poisson_ratio", d.poissonRatio},
                                  {"mass_damping", d.massDamping}, {"stiffness_damping", d.stiffnessDamping},
                                  {"friction", d.friction}, {"restitution", d.restitution},
                                  {"velocity", v(d.velocity)}, {"angular_velocity", v(d.angularVelocity)},
                                  {"rotation_axis", v(d.rotationAxis)}, {"rotation_degrees", d.rotationDegrees}};
  }
  for (std::size_t i = 0; i < s.solids.size(); ++i)
    if (std::isfinite(s.solids[i].hotBandHeight))
      j["solids"][i]["hot_band"] = {{"height", s.solids[i].hotBandHeight}, {"temperature", s.solids[i].hotBandTemperature}};
  j["shells"] = json::array();
  for (const auto& sh : s.shells)
    j["shells"].push_back({{"name", sh.name}, {"size", json::array({sh.width, sh.height})}, {"center", v(sh.center)},
                           {"u_axis", v(sh.uAxis)}, {"v_axis", v(sh.vAxis)}, {"lattice_spacing", sh.latticeSpacing},
                           {"refinement_levels", sh.refinementLevels}, {"temperature", sh.temperature},
                           {"burn", {{"point", json::array({sh.burnPoint.x(), sh.burnPoint.y()})},
                                     {"speed", sh.burnSpeed}, {"start", sh.burnStart}}}});
  for (std::size_t i = 0; i < s.shells.size(); ++i)
    if (s.shells[i].keep) j["shells"][i]["keep"] = shapeToJson(*s.shells[i].keep);
  for (std::size_t i = 0; i < s.shells.size(); ++i) {
    if (!s.shells[i].cloth) continue;
    const ClothDef& c = *s.shells[i].cloth;
    json pins = json::array();
    for (const Vec3d& q : c.pins) pins.push_back(json::array({q.x(), q.y()}));
    j["shells"][i]["cloth"] = {{"density", c.density}, {"stretch_stiffness", c.stretchStiffness},
                               {"poisson_ratio", c.poissonRatio}, {"bending_stiffness", c.bendingStiffness},
                               {"mass_damping", c.massDamping}, {"stiffness_damping", c.stiffnessDamping},
                               {"friction", c.friction}, {"thickness", c.thickness},
                               {"self_collision", c.selfCollision}, {"pins", pins}, {"pin_radius", c.pinRadius}};
  }
  for (std::size_t i = 0; i < s.shells.size(); ++i) {
    if (!s.shells[i].combustion) continue;
    const ShellCombustionDef& c = *s.shells[i].combustion;
    json ignite = json::array();
    for (const auto& ig : c.ignite)
      ignite.push_back({{"point", json::array({ig.point.x(), ig.point.y()})}, {"time", ig.time}, {"radius", ig.radius}});
    j["shells"][i]["combustion"] = {{"heat_transfer_rate", c.heatTransferRate},
                                    {"ignition_temperature", c.ignitionTemperature}, {"burn_rate", c.burnRate},
                                    {"y_max", c.yMax}, {"fuel_yield", c.fuelYield}, {"ignite", ignite}};
  }
  j["kinematic_objects"] = json::array();
  for (const KinematicDef& k : s.kinematics) {
    json path = json::array();
    for (const auto& [t, off] : k.path) path.push_back({{"time", t}, {"offset", v(off)}});
    j["kinematic_objects"].push_back({{"name", k.name}, {"shape", shapeToJson(k.shape)}, {"friction", k.friction},
                                      {"path", path}});
  }
  j["output"] = {{"vdb", s.output.vdb}, {"checkpoint_every", s.output.checkpointEvery},
                 {"keep_checkpoints", s.output.keepCheckpoints}};
  if (s.camera) j["camera"] = {{"position", v(s.camera->position)}, {"look_at", v(s.camera->lookAt)}, {"fov", s.camera->fov}};
  return j.dump(2) + "\n";
}

}  // namespace mb
