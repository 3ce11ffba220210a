// OpenVDB's ray tools for the preview. Like vdb_io.cpp, the only kind of file that includes OpenVDB:
// one such translation unit costs 12-18 s to compile (ENVIRONMENT.md).
#include "engine/io/vdb_render.h"

#include <openvdb/openvdb.h>
#include <openvdb/io/File.h>
#include <openvdb/tools/Interpolation.h>
#include <openvdb/tools/RayIntersector.h>

#include <algorithm>
#include <cmath>
#include <mutex>
#include <limits>
#include <optional>

#include "engine/core/parallel.h"

namespace mb {

namespace {
using openvdb::FloatGrid;
using RayD = openvdb::math::Ray<double>;
using LevelSetHit = openvdb::tools::LevelSetRayIntersector<FloatGrid>;
using VolumeSpans = openvdb::tools::VolumeRayIntersector<FloatGrid>;

void initVdb() {
  static std::once_flag once;
  std::call_once(once, [] { openvdb::initialize(); });
}

bool empty(const FloatGrid::Ptr& g) { return !g || g->tree().activeVoxelCount() == 0; }
}  // namespace

struct VdbFrameGrids::Impl {
  FloatGrid::Ptr density, temperature, flame, fuel, surface;
  FloatGrid::Ptr spans;  // union of the volume grids' active topology: where marching can find gas
  // Built once per frame (the volume intersector copies and dilates the topology); workers copy them.
  std::optional<VolumeSpans> spanMaster;
  std::optional<LevelSetHit> surfaceMaster;
  // Index box that cuts the liquid (setDomain; by default the faces of the surface's active voxels).
  Vec3d surfaceLo = Vec3d::Zero(), surfaceHi = Vec3d::Zero();
  double dx = 1;
  Vec3d voxel0 = Vec3d::Zero();  // world position of voxel (0,0,0)'s centre

  Vec3d toIndex(const Vec3d& w) const { return (w - voxel0) / dx; }
};

VdbFrameGrids::VdbFrameGrids(const std::filesystem::path& file) : impl_(std::make_unique<Impl>()) {
  // OpenVDB's loops (topology union, the intersector's dilation, the bounding box): see serialUnderTsan.
  serialUnderTsan([&] { load(file); });
}

void VdbFrameGrids::load(const std::filesystem::path& file) {
  initVdb();
  Impl& m = *impl_;
  openvdb::GridPtrVecPtr grids;
  try {
    openvdb::io::File f(file.string());
    f.open(false);
    grids = f.getGrids();
    f.close();
  } catch (const std::exception& e) {
    throw IoError(file, std::string("cannot read VDB: ") + e.what());
  }
  bool haveTransform = false;
  for (const auto& base : *grids) {
    const std::string name = base->getName();
    FloatGrid::Ptr* slot = name == "density" ? &m.density : name == "temperature" ? &m.temperature
                         : name == "flame" ? &m.flame : name == "fuel" ? &m.fuel : name == "surface" ? &m.surface : nullptr;
    if (!slot) continue;
    auto g = openvdb::gridPtrCast<FloatGrid>(base);
    if (!g) throw IoError(file, "grid '" + name + "' is " + base->valueType() + ", expected float");
    if (!g->hasUniformVoxels() || !g->transform().isLinear())
      throw IoError(file, "grid '" + name + "' has a non-uniform or non-linear transform");
    if ((name == "surface" || name == "fuel") && g->getGridClass() != openvdb::GRID_LEVEL_SET)
      throw IoError(file, "grid '" + name + "' is not a level set");
    const double dx = g->voxelSize()[0];
    const auto w0 = g->indexToWorld(openvdb::Vec3d(0, 0, 0));
    const Vec3d voxel0(w0.x(), w0.y(), w0.z());
    if (!haveTransform) {
      m.dx = dx;
      m.voxel0 = voxel0;
      haveTransform = true;
    } else if (std::abs(dx - m.dx) > 1e-9 * m.dx || (voxel0 - m.voxel0).norm() > 1e-6 * m.dx) {
      // The marcher samples every grid at the same index position.
      throw IoError(file, "grid '" + name + "' has a different transform from the frame's other grids");
    }
    *slot = g;
  }
  for (const auto* g : {&m.density, &m.temperature, &m.flame, &m.fuel}) {
    if (empty(*g)) continue;
    if (!m.spans) m.spans = FloatGrid::create(0.0f);
    m.spans->setTransform((*g)->transform().copy());
    m.spans->topologyUnion(**g);
  }
  if (m.surface && empty(m.surface)) m.surface.reset();
  // One dilation: trilinear samples reach half a voxel past the active ones.
  if (m.spans) m.spanMaster.emplace(*m.spans, 1);
  if (m.surface) {
    m.surfaceMaster.emplace(*m.surface);
    const openvdb::CoordBBox b = m.surface->evalActiveVoxelBoundingBox();
    m.surfaceLo = Vec3d(b.min().x(), b.min().y(), b.min().z()) - Vec3d::Constant(0.5);
    m.surfaceHi = Vec3d(b.max().x(), b.max().y(), b.max().z()) + Vec3d::Constant(0.5);
  }
}

VdbFrameGrids::~VdbFrameGrids() {
  serialUnderTsan([&] { impl_.reset(); });  // a tree's destruction runs in parallel inside OpenVDB
}
bool VdbFrameGrids::hasSurface() const { return bool(impl_->surface); }
bool VdbFrameGrids::hasVolume() const { return bool(impl_->spans); }
double VdbFrameGrids::voxelSize() const { return impl_->dx; }
void VdbFrameGrids::setDomain(const Vec3d& lo, const Vec3d& hi) {
  impl_->surfaceLo = impl_->toIndex(lo);
  impl_->surfaceHi = impl_->toIndex(hi);
}

struct VdbRayWorker::Impl {
  const VdbFrameGrids::Impl& g;
  std::optional<LevelSetHit> surfaceHit;
  std::optional<FloatGrid::ConstAccessor> surfaceAcc;
  std::optional<VolumeSpans> spans;
  std::optional<FloatGrid::ConstAccessor> density, temperature, flame, fuel;

  explicit Impl(const VdbFrameGrids::Impl& grids) : g(grids) {
    if (g.surface) {
      surfaceHit.emplace(*g.surfaceMaster);
      surfaceAcc.emplace(g.surface->getConstAccessor());
    }
    if (g.spans) spans.emplace(*g.spanMaster);
    if (g.density) density.emplace(g.density->getConstAccessor());
    if (g.temperature) temperature.emplace(g.temperature->getConstAccessor());
    if (g.flame) flame.emplace(g.flame->getConstAccessor());
    if (g.fuel) fuel.emplace(g.fuel->getConstAccessor());
  }
};

VdbRayWorker::VdbRayWorker(const VdbFrameGrids& grids) : impl_(std::make_unique<Impl>(grids.impl())) {}
VdbRayWorker::~VdbRayWorker() = default;

namespace {
float sample(FloatGrid::ConstAccessor& acc, const openvdb::Vec3d& x) {
  return openvdb::tools::BoxSampler::sample(acc, x);
}
}  // namespace

bool VdbRayWorker::surfaceHit(const Vec3d& o, const Vec3d& d, double tMax, double& t, Vec3d& normal) {
  Impl& m = *impl_;
  if (!m.surfaceHit) return false;
  // Index space with a unit direction: index time is world time / dx.
  const Vec3d e = m.g.toIndex(o);
  const double tEnd = std::min(tMax, 1e30) / m.g.dx;
  RayD ray(openvdb::Vec3d(e.x(), e.y(), e.z()), openvdb::Vec3d(d.x(), d.y(), d.z()), 1e-6, tEnd);
  auto& acc = *m.surfaceAcc;
  // Where the ray enters the surface's box from outside: liquid right there is cut by the box's face.
  double tIn = 0, tOut = std::numeric_limits<double>::infinity();
  int face = -1;
  for (int a = 0; a < 3; ++a) {
    if (d[a] == 0) {
      if (e[a] < m.g.surfaceLo[a] || e[a] > m.g.surfaceHi[a]) return false;
      continue;
    }
    double t0 = (m.g.surfaceLo[a] - e[a]) / d[a], t1 = (m.g.surfaceHi[a] - e[a]) / d[a];
    if (t0 > t1) std::swap(t0, t1);
    if (t0 > tIn) { tIn = t0; face = a; }
    tOut = std::min(tOut, t1);
  }
  if (tIn > tOut || tIn >= tEnd) return false;
  if (face >= 0) {
    // Sampled in the outermost layer of voxels, at its centres along the face's axis: a trilinear
    // sample at the face itself would mix in the background beyond the box and move the cut.
    Vec3d p = e + (tIn + 1e-4) * d;
    p[face] = std::round(p[face]);
    if (sample(acc, openvdb::Vec3d(p.x(), p.y(), p.z())) < 0) {
      t = tIn * m.g.dx;
      normal = Vec3d::Zero();
      normal[face] = d[face] > 0 ? -1 : 1;
      return true;
    }
  }
  openvdb::Vec3d xyz;
  double ti = 0;
  if (!m.surfaceHit->intersectsIS(ray, xyz, ti)) return false;
  if (!(ti < tEnd)) return false;
  t = ti * m.g.dx;
  const double h = 0.5;
  const Vec3d grad(sample(acc, xyz + openvdb::Vec3d(h, 0, 0)) - sample(acc, xyz - openvdb::Vec3d(h, 0, 0)),
                   sample(acc, xyz + openvdb::Vec3d(0, h, 0)) - sample(acc, xyz - openvdb::Vec3d(0, h, 0)),
                   sample(acc, xyz + openvdb::Vec3d(0, 0, h)) - sample(acc, xyz - openvdb::Vec3d(0, 0, h)));
  const double n = grad.norm();
  normal = n > 0 ? Vec3d(grad / n) : Vec3d(-d);
  return true;
}

void VdbRayWorker::march(const Vec3d& o, const Vec3d& d, double t0, double t1, const VolumeLook& look,
                         Vec3d& radiance, double& transmittance) {
  Impl& m = *impl_;
  if (!m.spans || !(t1 > t0) || transmittance <= 0) return;
  const double dx = m.g.dx;
  const Vec3d e = m.g.toIndex(o);
  const openvdb::Vec3d eye(e.x(), e.y(), e.z()), dir(d.x(), d.y(), d.z());
  RayD ray(eye, dir, std::max(t0 / dx, 1e-6), t1 / dx);
  if (!m.spans->setIndexRay(ray)) return;
  const double hIdx = look.stepVoxels, h = hIdx * dx;  // step in index and in world units
  const double glowSpan = std::max(look.maxTemperature - look.glowTemperature, 1.0);
  double a = 0, b = 0;
  while (m.spans->march(a, b)) {
    a = std::max(a, t0 / dx);
    b = std::min(b, t1 / dx);
    // Samples at (k + 1/2) h from the eye, whatever the span's ends.
    for (double k = std::ceil(a / hIdx - 0.5); (k + 0.5) * hIdx < b; k += 1) {
      const openvdb::Vec3d x = eye + dir * ((k + 0.5) * hIdx);
      double extinction = 0;
      Vec3d emit = Vec3d::Zero();
      if (m.density) {
        const double rho = std::max(0.0f, sample(*m.density, x));
        extinction = look.smokeExtinction * rho;
      }
      if (m.temperature) {
        const double T = sample(*m.temperature, x);
        if (T > look.glowTemperature) {
          const double s = std::min((T - look.glowTemperature) / glowSpan, 1.5);
          double w = look.emission * s * s;
          if (m.flame) w *= 1.0 + look.flameBoost * std::clamp(double(sample(*m.flame, x)), 0.0, 1.0);
          emit += w * blackbodyColor(T);
        }
      }
      if (m.fuel) {
        const double phi = sample(*m.fuel, x);
        if (phi < 0) emit += std::min(-phi / dx, 1.0) * look.coreColor;
      }
      const double alpha = 1.0 - std::exp(-extinction * h);
      radiance += transmittance * (alpha * look.smokeColor + h * emit);
      transmittance *= 1.0 - alpha;
      if (transmittance < 1e-3) { transmittance = 0; return; }
    }
  }
}

}  // namespace mb
