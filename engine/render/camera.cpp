#include "engine/render/camera.h"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "engine/scene/scene_def.h"

namespace mb {

PinholeCamera::PinholeCamera(const Vec3d& position, const Vec3d& lookAt, double fovDegrees, int width, int height)
    : eye_(position), width_(width), height_(height) {
  forward_ = (lookAt - position).normalized();
  Vec3d worldUp = Vec3d::UnitY();
  if (std::abs(forward_.dot(worldUp)) > 0.999) worldUp = -Vec3d::UnitZ();
  right_ = forward_.cross(worldUp).normalized();
  up_ = right_.cross(forward_);
  focal_ = 0.5 * height / std::tan(0.5 * fovDegrees * std::numbers::pi / 180.0);
}

PinholeCamera::PinholeCamera(const CameraDef& def, int width, int height)
    : PinholeCamera(def.position, def.lookAt, def.fov, width, height) {}

Vec3d PinholeCamera::direction(double px, double py) const {
  const double sx = (px - 0.5 * width_) / focal_, sy = (0.5 * height_ - py) / focal_;
  return (forward_ + sx * right_ + sy * up_).normalized();
}

bool PinholeCamera::project(const Vec3d& p, double& px, double& py, double& depth) const {
  const Vec3d d = p - eye_;
  depth = d.dot(forward_);
  if (depth <= 0) return false;
  px = 0.5 * width_ + focal_ * d.dot(right_) / depth;
  py = 0.5 * height_ - focal_ * d.dot(up_) / depth;
  return true;
}

CameraDef previewCamera(const Vec3d& origin, const Vec3d& size, double aspect) {
  CameraDef c;
  c.fov = 40.0;
  const Vec3d center = origin + 0.5 * size;
  const double tanY = std::tan(0.5 * c.fov * std::numbers::pi / 180.0), tanX = tanY * aspect;
  // The front face must fit with a 10% margin; the distance is measured to that face.
  const double margin = 1.1;
  const double dist = margin * std::max(0.5 * size.y() / tanY, 0.5 * size.x() / tanX);
  c.lookAt = center;
  c.position = center + Vec3d(0, 0, 0.5 * size.z() + dist);
  return c;
}

}  // namespace mb
