// Embree 3 behind SurfaceScene. Embree finds the closest hit; the attributes at the hit (normals,
// temperature, reaction) are interpolated here from the barycentric coordinates it reports.
#include "engine/render/surface_scene.h"

#include <embree3/rtcore.h>

#include <Eigen/Geometry>

#include <cstring>
#include <limits>
#include <mutex>
#include <stdexcept>
#include <string>

namespace mb {

namespace {

RTCDevice device() {
  // One device for the process: it owns Embree's global state, and creating one per frame costs.
  static RTCDevice dev = [] {
    RTCDevice d = rtcNewDevice(nullptr);
    if (!d) throw std::runtime_error("Embree: cannot create a device (error " + std::to_string(int(rtcGetDeviceError(nullptr))) + ")");
    return d;
  }();
  return dev;
}

void check(const char* what) {
  const RTCError e = rtcGetDeviceError(device());
  if (e != RTC_ERROR_NONE) throw std::runtime_error(std::string("Embree: ") + what + " failed (error " + std::to_string(int(e)) + ")");
}

}  // namespace

struct SurfaceScene::Impl {
  RTCScene scene = nullptr;
  struct Mesh {
    std::vector<std::array<int, 3>> faces;
    std::vector<Vec3f> normals;  // per vertex, area weighted
    std::vector<float> temperature, reaction;
  };
  std::vector<Mesh> meshes;            // by Embree geometry id of the triangle geometries
  std::vector<int> geometryMesh;       // geometry id -> mesh index, -1 for spheres
  bool committed = false;
  bool any = false;
};

SurfaceScene::SurfaceScene() : impl_(std::make_unique<Impl>()) {
  impl_->scene = rtcNewScene(device());
  check("rtcNewScene");
  // Robust traversal: no rays slipping between the triangles that meet along an edge.
  rtcSetSceneFlags(impl_->scene, RTC_SCENE_FLAG_ROBUST);
}

SurfaceScene::~SurfaceScene() {
  if (impl_->scene) rtcReleaseScene(impl_->scene);
}

void SurfaceScene::addMesh(const std::vector<Vec3f>& vertices, const std::vector<std::array<int, 3>>& faces,
                           std::vector<float> temperature, std::vector<float> reaction) {
  if (faces.empty() || vertices.empty()) return;
  const std::size_t nv = vertices.size();
  if (!temperature.empty() && temperature.size() != nv) throw std::invalid_argument("SurfaceScene: temperature is not per vertex");
  if (!reaction.empty() && reaction.size() != nv) throw std::invalid_argument("SurfaceScene: reaction is not per vertex");
  RTCGeometry geom = rtcNewGeometry(device(), RTC_GEOMETRY_TYPE_TRIANGLE);
  auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), nv));
  auto* ib = static_cast<unsigned*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(unsigned), faces.size()));
  check("allocating a triangle buffer");
  for (std::size_t i = 0; i < nv; ++i) std::memcpy(vb + 3 * i, vertices[i].data(), 3 * sizeof(float));
  Impl::Mesh m;
  m.faces = faces;
  m.normals.assign(nv, Vec3f::Zero());
  for (std::size_t f = 0; f < faces.size(); ++f) {
    const auto& t = faces[f];
    for (int c = 0; c < 3; ++c) {
      if (t[c] < 0 || std::size_t(t[c]) >= nv) throw std::invalid_argument("SurfaceScene: face index out of range");
      ib[3 * f + c] = unsigned(t[c]);
    }
    // Serial accumulation in face order: the same normals at any thread count.
    const Vec3f n = (vertices[t[1]] - vertices[t[0]]).cross(vertices[t[2]] - vertices[t[0]]);
    for (int c = 0; c < 3; ++c) m.normals[t[c]] += n;
  }
  for (Vec3f& n : m.normals) {
    const float l = n.norm();
    if (l > 0) n /= l;
  }
  m.temperature = std::move(temperature);
  m.reaction = std::move(reaction);
  rtcCommitGeometry(geom);
  const unsigned id = rtcAttachGeometry(impl_->scene, geom);
  rtcReleaseGeometry(geom);
  check("adding a mesh");
  if (impl_->geometryMesh.size() <= id) impl_->geometryMesh.resize(id + 1, -1);
  impl_->geometryMesh[id] = int(impl_->meshes.size());
  impl_->meshes.push_back(std::move(m));
  impl_->any = true;
}

void SurfaceScene::addSpheres(const std::vector<Vec3f>& centers, const std::vector<float>& radii) {
  if (centers.empty()) return;
  if (radii.size() != 1 && radii.size() != centers.size()) throw std::invalid_argument("SurfaceScene: one radius per sphere, or one for all");
  RTCGeometry geom = rtcNewGeometry(device(), RTC_GEOMETRY_TYPE_SPHERE_POINT);
  auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT4, 4 * sizeof(float), centers.size()));
  check("allocating a sphere buffer");
  for (std::size_t i = 0; i < centers.size(); ++i) {
    vb[4 * i] = centers[i].x();
    vb[4 * i + 1] = centers[i].y();
    vb[4 * i + 2] = centers[i].z();
    vb[4 * i + 3] = radii.size() == 1 ? radii[0] : radii[i];
  }
  rtcCommitGeometry(geom);
  const unsigned id = rtcAttachGeometry(impl_->scene, geom);
  rtcReleaseGeometry(geom);
  check("adding spheres");
  if (impl_->geometryMesh.size() <= id) impl_->geometryMesh.resize(id + 1, -1);
  impl_->geometryMesh[id] = -1;
  impl_->any = true;
}

void SurfaceScene::commit() {
  rtcCommitScene(impl_->scene);
  check("building the scene");
  impl_->committed = true;
}

bool SurfaceScene::empty() const { return !impl_->any; }

bool SurfaceScene::intersect(const Vec3d& o, const Vec3d& d, double tMax, SurfaceHit& hit) const {
  const Impl& m = *impl_;
  if (!m.any || !m.committed) return false;
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRayHit rh;
  rh.ray.org_x = float(o.x()); rh.ray.org_y = float(o.y()); rh.ray.org_z = float(o.z());
  rh.ray.dir_x = float(d.x()); rh.ray.dir_y = float(d.y()); rh.ray.dir_z = float(d.z());
  rh.ray.tnear = 0.0f;
  rh.ray.tfar = tMax < double(std::numeric_limits<float>::max()) ? float(tMax) : std::numeric_limits<float>::infinity();
  rh.ray.time = 0.0f;
  rh.ray.mask = 0xFFFFFFFFu;
  rh.ray.id = 0;
  rh.ray.flags = 0;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.primID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(m.scene, &ctx, &rh);
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return false;
  hit = SurfaceHit{};
  hit.t = rh.ray.tfar;
  const int meshIndex = m.geometryMesh[rh.hit.geomID];
  Vec3d n;
  if (meshIndex < 0) {
    hit.sphere = true;
    n = Vec3d(rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z);
  } else {
    const Impl::Mesh& mesh = m.meshes[meshIndex];
    const auto& f = mesh.faces[rh.hit.primID];
    const double u = rh.hit.u, v = rh.hit.v, w = 1.0 - u - v;
    // Embree's barycentrics: the hit is w p0 + u p1 + v p2.
    n = (w * mesh.normals[f[0]] + u * mesh.normals[f[1]] + v * mesh.normals[f[2]]).cast<double>();
    if (n.squaredNorm() == 0) n = Vec3d(rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z);
    hit.mesh = meshIndex;
    if (!mesh.temperature.empty()) {
      hit.hasTemperature = true;
      hit.temperature = float(w * mesh.temperature[f[0]] + u * mesh.temperature[f[1]] + v * mesh.temperature[f[2]]);
    }
    if (!mesh.reaction.empty()) {
      hit.hasReaction = true;
      hit.reaction = float(w * mesh.reaction[f[0]] + u * mesh.reaction[f[1]] + v * mesh.reaction[f[2]]);
    }
  }
  const double len = n.norm();
  n = len > 0 ? Vec3d(n / len) : Vec3d(-d);
  if (n.dot(d) > 0) n = -n;  // two-sided: sheets and open pieces are seen from either side
  hit.normal = n;
  return true;
}

}  // namespace mb
