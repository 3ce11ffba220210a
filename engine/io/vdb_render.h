#pragma once
/// \file
/// Rays through one frame's VDB file, for the preview (engine/render/preview.h): the liquid's `surface`
/// level set hit by OpenVDB's level-set ray intersector, and smoke and fire (`density`, `temperature`,
/// `flame`, `fuel`) marched front to back over the active leaves that OpenVDB's volume ray intersector
/// finds. OpenVDB stays inside vdb_render.cpp. Nothing here knows of the World: it reads the files a run
/// wrote.
#include <filesystem>
#include <memory>

#include "engine/grid/grid.h"
#include "engine/io/io_error.h"
#include "engine/render/volume_look.h"

namespace mb {

/// The grids of one fluid.NNNN.vdb that the preview draws; absent grids are simply not drawn.
class VdbFrameGrids {
 public:
  /// Reads the file. Throws IoError when it cannot be read or a grid it names has the wrong type.
  explicit VdbFrameGrids(const std::filesystem::path& file);
  ~VdbFrameGrids();
  VdbFrameGrids(const VdbFrameGrids&) = delete;
  VdbFrameGrids& operator=(const VdbFrameGrids&) = delete;

  bool hasSurface() const;  ///< a non-empty `surface` level set
  bool hasVolume() const;   ///< any of density, temperature, flame, fuel with active voxels
  double voxelSize() const;
  /// The fluid domain's world box. Liquid that reaches its walls has no zero crossing there (the grid
  /// ends): surfaceHit cuts it by the box, so water in a tank is closed at the walls. Without a call,
  /// the box of the surface's active voxels.
  void setDomain(const Vec3d& lo, const Vec3d& hi);

  struct Impl;
  const Impl& impl() const { return *impl_; }

 private:
  void load(const std::filesystem::path& file);
  std::unique_ptr<Impl> impl_;
};

/// One thread's view of a VdbFrameGrids: its own accessors and intersectors (OpenVDB's are not thread
/// safe). Every answer depends only on the ray and the grids, never on which worker computed it, so
/// pictures are the same at any thread count.
class VdbRayWorker {
 public:
  explicit VdbRayWorker(const VdbFrameGrids& grids);
  ~VdbRayWorker();

  /// First crossing of the liquid surface along o + t d (d unit) with t in (0, tMax): t and the unit
  /// outward normal (the level set's gradient).
  bool surfaceHit(const Vec3d& o, const Vec3d& d, double tMax, double& t, Vec3d& normal);

  /// Smoke and fire between t0 and t1 (world distances along o + t d, d unit): adds the radiance that
  /// reaches o to `radiance` and multiplies `transmittance` by what the gas lets through. Samples sit
  /// at fixed distances (k + 1/2) h from o, so a ray's result does not depend on where spans split.
  void march(const Vec3d& o, const Vec3d& d, double t0, double t1, const VolumeLook& look, Vec3d& radiance,
             double& transmittance);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mb
