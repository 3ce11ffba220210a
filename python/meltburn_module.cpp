// The `meltburn` Python module (issue 15): scenes from dicts or files through the JSON loader, a
// Simulation stepped frame by frame with callbacks, every component array as a numpy view, states in
// memory and on disk, and bakes through the Runner. A thin layer: each thing goes through the engine's
// one way of doing it (parseScene, Simulation, the FieldVisitor enumeration, the checkpoint I/O, runBake).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cmath>
#include <exception>
#include <iostream>
#include <memory>
#include <string>
#include <type_traits>
#include <utility>
#include <variant>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/core/simulation.h"
#include "engine/io/checkpoint.h"
#include "engine/run/runner.h"
#include "engine/scene/scene_json.h"

namespace py = pybind11;
using json = nlohmann::json;

namespace {

// The module's exception types, created once at import and kept for the life of the process.
PyObject* gSceneError = nullptr;
PyObject* gCancelled = nullptr;
PyObject* gSimulationError = nullptr;
PyObject* gIoError = nullptr;

// Raises `type(message)` with extra attributes (the JSON path, the failing system...).
void raise(PyObject* type, const std::string& message, std::initializer_list<std::pair<const char*, py::object>> attrs) {
  py::object err = py::reinterpret_borrow<py::object>(type)(message);
  for (const auto& [name, value] : attrs) err.attr(name) = value;
  PyErr_SetObject(type, err.ptr());
}

// ---- dicts <-> JSON ----------------------------------------------------------------------------------

// A Python value as JSON, for parseScene. What JSON cannot hold (a set, NaN, an object) is a bad scene,
// named by its JSON path like every other error of the loader.
json toJson(py::handle v, const std::string& path) {
  if (v.is_none()) return nullptr;
  if (py::isinstance<py::bool_>(v)) return v.cast<bool>();  // before int: bool is an int in Python
  if (py::isinstance<py::int_>(v)) {
    try {
      return v.cast<long long>();
    } catch (const py::cast_error&) {
      throw mb::SceneError(path, "integer out of range");
    }
  }
  if (py::isinstance<py::float_>(v)) {
    const double d = v.cast<double>();
    if (!std::isfinite(d)) throw mb::SceneError(path, "not a finite number (JSON has no NaN or infinity)");
    return d;
  }
  if (py::isinstance<py::str>(v)) return v.cast<std::string>();
  if (py::isinstance<py::dict>(v)) {
    json j = json::object();
    for (auto [key, value] : v.cast<py::dict>()) {
      if (!py::isinstance<py::str>(key)) throw mb::SceneError(path, "keys must be strings, got " + std::string(py::repr(key)));
      const std::string k = key.cast<std::string>();
      j[k] = toJson(value, path + "/" + k);
    }
    return j;
  }
  if (py::isinstance<py::list>(v) || py::isinstance<py::tuple>(v)) {
    json j = json::array();
    std::size_t i = 0;
    for (py::handle item : v) j.push_back(toJson(item, path + "/" + std::to_string(i++)));
    return j;
  }
  // numpy arrays and scalars (np.int64 is not a Python int) become lists and numbers.
  if (py::hasattr(v, "tolist") && py::hasattr(v, "dtype")) return toJson(v.attr("tolist")(), path);
  throw mb::SceneError(path, "a " + std::string(py::str(v.get_type().attr("__name__"))) + " is not a JSON value");
}

py::object fromJson(const json& j) {
  switch (j.type()) {
    case json::value_t::null: return py::none();
    case json::value_t::boolean: return py::bool_(j.get<bool>());
    case json::value_t::number_integer: return py::int_(j.get<long long>());
    case json::value_t::number_unsigned: return py::int_(j.get<unsigned long long>());
    case json::value_t::number_float: return py::float_(j.get<double>());
    case json::value_t::string: return py::str(j.get<std::string>());
    case json::value_t::array: {
      py::list l;
      for (const json& x : j) l.append(fromJson(x));
      return l;
    }
    case json::value_t::object: {
      py::dict d;
      for (const auto& [k, x] : j.items()) d[py::str(k)] = fromJson(x);
      return d;
    }
    default: return py::none();
  }
}

// ---- fields ------------------------------------------------------------------------------------------

// One array of the world, found by the FieldVisitor enumeration (the checkpoint's), under its checkpoint
// name ("fluid/SmokeDensity/value"; derived points such as "torus/SolidMesh/node_positions" besides).
using FieldPtr = std::variant<mb::Array3f*, mb::Array3u8*, std::vector<float>*, std::vector<double>*,
                              std::vector<std::int64_t>*, std::vector<std::uint8_t>*, std::vector<std::int8_t>*,
                              std::vector<mb::Vec3f>*>;
struct FieldRef {
  std::string name;
  mb::FieldRole role;
  FieldPtr ptr;
};

struct Collect final : mb::World::NamedVisitor, mb::FieldVisitor {
  std::vector<FieldRef> out;
  std::string prefix;
  void begin(const std::string& p) override { prefix = p; }
  mb::FieldVisitor& fields() override { return *this; }
  void add(std::string_view n, mb::FieldRole r, FieldPtr p) { out.push_back({prefix + std::string(n), r, p}); }
  void grid(std::string_view n, mb::Array3f& a, mb::FieldRole r) override { add(n, r, &a); }
  void grid(std::string_view n, mb::Array3u8& a, mb::FieldRole r) override { add(n, r, &a); }
  void values(std::string_view n, std::vector<float>& a, mb::FieldRole r) override { add(n, r, &a); }
  void values(std::string_view n, std::vector<double>& a, mb::FieldRole r) override { add(n, r, &a); }
  void values(std::string_view n, std::vector<std::int64_t>& a, mb::FieldRole r) override { add(n, r, &a); }
  void values(std::string_view n, std::vector<std::uint8_t>& a, mb::FieldRole r) override { add(n, r, &a); }
  void values(std::string_view n, std::vector<std::int8_t>& a, mb::FieldRole r) override { add(n, r, &a); }
  void points(std::string_view n, std::vector<mb::Vec3f>& a, mb::FieldRole r) override { add(n, r, &a); }
};

static_assert(sizeof(mb::Vec3f) == 3 * sizeof(float), "an (N, 3) view needs Vec3f unpadded");

// A view of an array whose length changes during a run (particles, mesh nodes). Its allocation does not
// outlive a step that resizes it, so before anything that may (a step, a load) the array is detached: the
// view keeps the allocation and its values, the engine continues on a copy. Shared by every view of one
// allocation.
struct Detachable {
  virtual ~Detachable() = default;
  virtual void detach() = 0;
  virtual const void* live() const = 0;  // the engine's array while attached, else null
};
template <class T>
struct DetachableValues final : Detachable {
  std::vector<T>* engine = nullptr;
  std::vector<T> kept;
  void detach() override {
    if (!engine) return;
    kept = std::move(*engine);
    *engine = kept;
    engine = nullptr;
  }
  const void* live() const override { return engine; }
};

// ---- the simulation ----------------------------------------------------------------------------------

struct PySimulation {
  std::unique_ptr<mb::Simulation> sim;
  py::object onSubstep = py::none(), onFrame = py::none();
  std::exception_ptr callbackError;  // a Python callback's exception, raised once the step has stopped
  bool stepping = false;   // inside step_frame, the GIL released
  bool inCallback = false;  // the engine is paused in one of our callbacks
  std::vector<std::weak_ptr<Detachable>> views;

  std::vector<FieldRef> fields() {
    checkPaused("fields");
    Collect c;
    sim->world().visitFields(c);
    return c.out;
  }
  void detachViews() {
    for (auto& w : views)
      if (auto d = w.lock()) d->detach();
    views.clear();
  }
  // Changes (a step, a load, new callbacks) wait for the step to end; reads need the engine paused: not
  // stepping, or stopped in a callback. Another Python thread may run while the engine steps.
  void checkIdle(const char* what) const {
    if (stepping) throw std::runtime_error(std::string(what) + ": not allowed while the simulation is stepping");
  }
  void checkPaused(const char* what) const {
    if (stepping && !inCallback)
      throw std::runtime_error(std::string(what) + ": the simulation is stepping in another thread");
  }
  // Before the engine changes the arrays' lengths: step, load.
  void beginChange(const char* what) {
    checkIdle(what);
    detachViews();
  }
  // Calls a Python callback from inside the step; false cancels. Its exception also cancels, and is
  // raised by step_frame. A view taken in the callback is detached before the next substep.
  bool call(const py::object& fn, py::object arg) {
    py::gil_scoped_acquire gil;
    inCallback = true;
    bool carryOn = false;
    try {
      py::object r = fn(arg);
      const int truth = r.is_none() ? 1 : PyObject_IsTrue(r.ptr());
      if (truth < 0) throw py::error_already_set();  // a value with no truth (a numpy array)
      carryOn = truth != 0;
    } catch (py::error_already_set&) {
      callbackError = std::current_exception();
    }
    inCallback = false;
    detachViews();
    return carryOn;
  }
};

py::object parseStatsLine(const mb::Simulation& sim, const mb::FrameReport& rep) {
  return fromJson(json::parse(mb::statsLine(sim.scene(), rep, sim.threads())));
}

// The substep hook is always there: besides the host's callback it looks for Ctrl-C, so an interrupt stops
// a long frame at the next substep (KeyboardInterrupt) instead of at its end.
void setCallbacks(PySimulation& s) {
  s.sim->onSubstep([&s](const mb::SubstepInfo& i) {
    py::gil_scoped_acquire gil;
    if (PyErr_CheckSignals() != 0) {
      s.callbackError = std::make_exception_ptr(py::error_already_set());
      return false;
    }
    if (s.onSubstep.is_none()) return true;
    py::dict d;
    d["frame"] = i.frame;
    d["substep"] = i.substep;
    d["dt"] = i.dt;
    d["time"] = i.time;
    d["frame_fraction"] = i.frameFraction;
    return s.call(s.onSubstep, std::move(d));
  });
  if (s.onFrame.is_none()) {
    s.sim->onFrame(nullptr);
  } else {
    s.sim->onFrame([&s](const mb::FrameReport& r) {
      py::gil_scoped_acquire gil;
      return s.call(s.onFrame, parseStatsLine(*s.sim, r));
    });
  }
}

py::object stepFrame(PySimulation& s) {
  s.beginChange("step_frame");
  s.stepping = true;
  mb::FrameReport rep;
  std::exception_ptr failure;
  {
    py::gil_scoped_release release;  // the engine's threads run without Python; callbacks take the GIL back
    try {
      rep = s.sim->stepFrame();
    } catch (...) {
      failure = std::current_exception();
    }
  }
  s.stepping = false;
  if (s.callbackError) std::rethrow_exception(std::exchange(s.callbackError, nullptr));
  if (failure) std::rethrow_exception(failure);
  return parseStatsLine(*s.sim, rep);
}

// A numpy array over the engine's memory. Grids keep their allocation for the whole run (their shape is
// the scene's), so their views alias the engine for as long as the simulation lives; other arrays are
// detached before a step or load (Detachable). State arrays are writable, derived ones read-only.
py::array view(PySimulation& s, py::object self, const FieldRef& f) {
  const bool writable = f.role == mb::FieldRole::State;
  py::array out = std::visit(
      [&](auto* p) -> py::array {
        using A = std::remove_pointer_t<decltype(p)>;
        if constexpr (std::is_same_v<A, mb::Array3f> || std::is_same_v<A, mb::Array3u8>) {
          using T = typename std::remove_reference_t<decltype(p->data)>::value_type;
          // x fastest (engine/grid/array3.h), so a[i, j, k] is cell (i, j, k): Fortran-order strides.
          const py::ssize_t s0 = sizeof(T);
          // A grid sized on first use (the solids' face velocities) has nothing to alias until then.
          if (p->size() == 0) return py::array(py::dtype::of<T>(), {py::ssize_t(p->nx), py::ssize_t(p->ny), py::ssize_t(p->nz)});
          return py::array(py::dtype::of<T>(), {py::ssize_t(p->nx), py::ssize_t(p->ny), py::ssize_t(p->nz)},
                           {s0, s0 * p->nx, s0 * p->nx * p->ny}, p->ptr(), self);
        } else {
          using E = typename A::value_type;
          constexpr bool vec3 = std::is_same_v<E, mb::Vec3f>;
          using T = std::conditional_t<vec3, float, E>;
          const std::vector<py::ssize_t> shape = vec3 ? std::vector<py::ssize_t>{py::ssize_t(p->size()), 3}
                                                      : std::vector<py::ssize_t>{py::ssize_t(p->size())};
          const std::vector<py::ssize_t> strides = vec3 ? std::vector<py::ssize_t>{py::ssize_t(sizeof(E)), py::ssize_t(sizeof(T))}
                                                        : std::vector<py::ssize_t>{py::ssize_t(sizeof(E))};
          if (p->empty()) return py::array(py::dtype::of<T>(), shape, strides);  // nothing to alias
          std::shared_ptr<DetachableValues<E>> d;
          for (auto& w : s.views)
            if (auto e = w.lock(); e && e->live() == p) d = std::static_pointer_cast<DetachableValues<E>>(e);
          if (!d) {
            d = std::make_shared<DetachableValues<E>>();
            d->engine = p;
            s.views.push_back(d);
          }
          // The capsule owns the shared detachable (which may come to own the memory) and the simulation.
          struct Keep {
            std::shared_ptr<Detachable> d;
            py::object sim;
          };
          py::capsule base(new Keep{d, self}, [](void* k) { delete static_cast<Keep*>(k); });
          return py::array(py::dtype::of<T>(), shape, strides, reinterpret_cast<const T*>(p->data()), base);
        }
      },
      f.ptr);
  if (!writable) out.attr("setflags")(py::arg("write") = false);
  return out;
}

py::object field(py::object self, const std::string& name) {
  PySimulation& s = self.cast<PySimulation&>();
  for (const FieldRef& f : s.fields())
    if (f.name == name) return view(s, self, f);
  throw py::key_error("no field '" + name + "' (sim.fields() lists them)");
}

}  // namespace

PYBIND11_MODULE(meltburn, m) {
  m.doc() = "meltburn: melting and burning solids into liquids and gases (Losasso et al. 2006)";
  m.attr("__version__") = MELTBURN_VERSION;

  gSceneError = PyErr_NewExceptionWithDoc("meltburn.SceneError",
                                          "A bad scene; `path` is the JSON path of the field at fault.", PyExc_ValueError, nullptr);
  gCancelled = PyErr_NewExceptionWithDoc("meltburn.Cancelled",
                                         "A callback returned False: the frame stopped mid-way.", PyExc_RuntimeError, nullptr);
  gSimulationError = PyErr_NewExceptionWithDoc("meltburn.SimulationError",
                                               "A system failed while running; `system` and `frame` name it.",
                                               PyExc_RuntimeError, nullptr);
  gIoError = PyErr_NewExceptionWithDoc("meltburn.IoError", "A file could not be read or written.", PyExc_OSError, nullptr);
  m.add_object("SceneError", py::handle(gSceneError));
  m.add_object("Cancelled", py::handle(gCancelled));
  m.add_object("SimulationError", py::handle(gSimulationError));
  m.add_object("IoError", py::handle(gIoError));
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const mb::SceneError& e) {
      raise(gSceneError, e.what(), {{"path", py::str(e.path)}});
    } catch (const mb::Cancelled& e) {
      PyErr_SetString(gCancelled, e.what());
    } catch (const mb::SystemError& e) {
      raise(gSimulationError, e.what(), {{"system", py::str(e.system)}, {"frame", py::int_(e.frame)}});
    } catch (const mb::IoError& e) {
      raise(gIoError, e.what(), {{"path", py::str(e.path.string())}});
    }
  });

  py::class_<mb::SceneDef>(m, "Scene", "A validated scene, as the JSON loader builds it (README.md, \"Scene files\").")
      .def_static("from_dict", [](py::dict d) { return mb::parseScene(toJson(d, "").dump()); }, py::arg("scene"),
                  "Builds a scene from a dict of the JSON format: same defaults and validation (raises SceneError "
                  "naming the JSON path). Mesh files are relative to the current directory.")
      .def_static("load", [](const std::string& path) { return mb::loadScene(path); }, py::arg("path"),
                  "Loads a scene file (mesh files relative to it).")
      .def("to_dict", [](const mb::SceneDef& s) { return fromJson(json::parse(mb::sceneToJson(s))); },
           "The resolved scene, every default filled in (what DIR/scene.json holds).")
      .def_property_readonly("name", [](const mb::SceneDef& s) { return s.name; })
      .def_property_readonly("frames", [](const mb::SceneDef& s) { return s.frames; })
      .def_property_readonly("fps", [](const mb::SceneDef& s) { return s.fps; })
      .def("__repr__", [](const mb::SceneDef& s) { return "<meltburn.Scene '" + s.name + "'>"; });

  py::class_<mb::StateArchive>(m, "State", "A whole simulation state in memory (Simulation.save_state).")
      .def("hash", &mb::StateArchive::hash, "The state_hash of this state.")
      .def_property_readonly("nbytes", &mb::StateArchive::byteSize);

  py::class_<PySimulation>(m, "Simulation", "A scene's world and step graph, stepped frame by frame.")
      .def(py::init([](const mb::SceneDef& scene, int threads) {
             if (threads < 0) throw py::value_error("threads: must be 0 (all cores) or more");
             auto s = std::make_unique<PySimulation>();
             {
               py::gil_scoped_release release;
               s->sim = std::make_unique<mb::Simulation>(scene, mb::SimulationOptions{.threads = threads});
             }
             setCallbacks(*s);
             return s;
           }),
           py::arg("scene"), py::arg("threads") = 0, "threads: worker threads, 0 = all cores.")
      .def("step_frame", &stepFrame,
           "Runs substeps to the next frame boundary and returns the frame's stats.jsonl object. Raises "
           "Cancelled when a callback returned False (the state is then mid-frame: load a saved one), or the "
           "callback's own exception.")
      .def("on_substep",
           [](PySimulation& s, py::object fn) { s.checkIdle("on_substep"); s.onSubstep = fn; setCallbacks(s); },
           py::arg("fn").none(true),
           "fn(info) after each substep, info = {frame, substep, dt, time, frame_fraction}; returning False "
           "cancels. None removes it.")
      .def("on_frame",
           [](PySimulation& s, py::object fn) { s.checkIdle("on_frame"); s.onFrame = fn; setCallbacks(s); },
           py::arg("fn").none(true), "fn(report) after each frame, report as step_frame returns it; False cancels.")
      .def_property_readonly("frame", [](const PySimulation& s) { return s.sim->frame(); }, "Frames completed.")
      .def_property_readonly("time", [](const PySimulation& s) { return s.sim->time(); }, "Simulated time, s.")
      .def_property_readonly("threads", [](const PySimulation& s) { return s.sim->threads(); })
      .def_property_readonly("scene", [](const PySimulation& s) { return s.sim->scene(); },
                             "The scene as the simulation resolved it.")
      .def("fields",
           [](PySimulation& s) {
             py::list names;
             for (const FieldRef& f : s.fields()) names.append(f.name);
             return names;
           },
           "The names of every array, as in a checkpoint: ENTITY/Component/array.")
      .def("field", &field, py::arg("name"),
           "A numpy view of an array, no copy. Grids are (nx, ny, nz), a[i, j, k] = cell (i, j, k), and follow "
           "the engine for the simulation's life; node positions and vectors are (N, 3). State arrays are "
           "writable (the next step sees a write), derived ones read-only. An array whose length can change "
           "(particles, meshes) is detached at the next step or load: the view keeps the values it had.")
      .def("save_state",
           [](PySimulation& s) {
             s.checkPaused("save_state");
             return s.sim->saveState();
           },
           "The whole state, in memory.")
      .def("load_state",
           [](PySimulation& s, const mb::StateArchive& state) {
             s.beginChange("load_state");
             s.sim->loadState(state);
           },
           py::arg("state"))
      .def("save_checkpoint",
           [](PySimulation& s, const std::string& path) {
             s.checkPaused("save_checkpoint");
             // As the Runner writes it (with the resolved scene), so a bake's tools can read it.
             mb::StateArchive& state = s.sim->snapshot();
             state.text["scene"] = mb::sceneToJson(s.sim->scene());
             py::gil_scoped_release release;
             mb::writeCheckpoint(path, state);
           },
           py::arg("path"), "Writes the state as an HDF5 checkpoint (DIR/checkpoints/state.NNNN.h5's format).")
      .def("load_checkpoint",
           [](PySimulation& s, const std::string& path) {
             s.beginChange("load_checkpoint");
             py::gil_scoped_release release;
             s.sim->loadState(mb::readCheckpoint(path));
           },
           py::arg("path"), "Loads a checkpoint of this scene, written by save_checkpoint or by a bake.")
      .def("state_hash",
           [](PySimulation& s) {
             s.checkPaused("state_hash");
             return s.sim->stateHash();
           },
           "The state_hash (stats.jsonl prints it as 16 hex digits).");

  m.def(
      "run",
      [](const mb::SceneDef& scene, const std::string& out, int frames, int threads, bool resume, bool quiet,
         bool force) {
        if (threads < 0) throw py::value_error("threads: must be 0 (all cores) or more");
        if (frames == 0 || frames < -1) throw py::value_error("frames: must be at least 1 (or -1: the scene's)");
        mb::RunOptions o;
        o.outDir = out;
        o.frames = frames;
        o.threads = threads;
        o.resume = resume;
        o.quiet = quiet;
        o.force = force;
        mb::RunResult r;
        {
          py::gil_scoped_release release;
          r = mb::runBake(scene, o, std::cerr);  // progress on stderr, as `meltburn run`
        }
        py::dict d;
        d["first_frame"] = r.firstFrame;
        d["last_frame"] = r.lastFrame;
        d["state_hash"] = r.lastHash;
        return d;
      },
      py::arg("scene"), py::arg("out") = "out", py::arg("frames") = -1, py::arg("threads") = 0,
      py::arg("resume") = false, py::arg("quiet") = false, py::arg("force") = false,
      "Bakes a scene as `meltburn run` does: DIR/scene.json, frames, checkpoints, stats.jsonl, last_frame. "
      "frames = -1 keeps the scene's.");
}
