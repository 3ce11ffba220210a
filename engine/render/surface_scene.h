#pragma once
/// \file
/// Triangles and spheres for the preview's rays (Embree 3, whose headers stay in surface_scene.cpp):
/// the solids' embedded surfaces from their PLY files, with per-vertex temperature and reaction
/// coordinate where the file has them, and the spray's particles as small spheres.
#include <array>
#include <memory>
#include <vector>

#include "engine/grid/grid.h"

namespace mb {

struct SurfaceHit {
  double t = 0;                 ///< distance along the (unit) ray
  Vec3d normal = Vec3d::Zero(); ///< unit shading normal, facing the ray's origin
  bool sphere = false;          ///< a spray particle (else a mesh triangle)
  int mesh = -1;                ///< which addMesh call, for triangles
  float temperature = 0;        ///< interpolated at the hit, when the mesh has temperatures
  float reaction = 0;           ///< interpolated at the hit, when the mesh has a reaction coordinate
  bool hasTemperature = false, hasReaction = false;
};

class SurfaceScene {
 public:
  SurfaceScene();
  ~SurfaceScene();
  SurfaceScene(const SurfaceScene&) = delete;
  SurfaceScene& operator=(const SurfaceScene&) = delete;

  /// A triangle mesh in world space. `temperature` and `reaction` are per vertex, or empty when the
  /// file has no such property. Degenerate meshes (no faces) are skipped.
  void addMesh(const std::vector<Vec3f>& vertices, const std::vector<std::array<int, 3>>& faces,
               std::vector<float> temperature, std::vector<float> reaction);
  /// Spheres at `centers` with `radii` (one each, or one radius for all when radii has one entry).
  void addSpheres(const std::vector<Vec3f>& centers, const std::vector<float>& radii);
  /// Builds the acceleration structure; call once after the last add and before intersect.
  void commit();
  bool empty() const;
  /// Closest hit with t in (0, tMax). Thread safe after commit.
  bool intersect(const Vec3d& o, const Vec3d& d, double tMax, SurfaceHit& hit) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mb
