#pragma once
/// \file
/// A pinhole camera for the preview: one ray through the centre of each pixel, and the inverse
/// (a world point to its pixel) that the tests use to compare pictures with the fields they show.
#include "engine/grid/grid.h"

namespace mb {

struct CameraDef;

/// y is up in the world (the engine's convention); the picture's rows go down from its top.
class PinholeCamera {
 public:
  /// fovDegrees is the vertical field of view. `up` is +y unless the camera looks along y, then -z.
  PinholeCamera(const Vec3d& position, const Vec3d& lookAt, double fovDegrees, int width, int height);
  PinholeCamera(const CameraDef& def, int width, int height);

  int width() const { return width_; }
  int height() const { return height_; }
  const Vec3d& position() const { return eye_; }
  /// Unit direction of the ray through pixel coordinates (px, py): (x + 0.5, y + 0.5) is the centre of
  /// pixel (x, y).
  Vec3d direction(double px, double py) const;
  /// Pixel coordinates of world point p (continuous, pixel (x, y) spans [x, x+1)); depth is the distance
  /// along the view axis, <= 0 behind the camera.
  bool project(const Vec3d& p, double& px, double& py, double& depth) const;
  /// Pixels per unit of tan(angle) from the axis: the focal length in pixels.
  double focalPixels() const { return focal_; }

 private:
  Vec3d eye_, forward_, right_, up_;
  int width_, height_;
  double focal_;
};

/// The scene's camera, or where none is set the default: the domain box (origin, size) seen from its
/// front (the +z side), looking along -z at its centre with a 40 degree vertical field, far enough back
/// that the whole box fits the picture's width and height with a margin.
CameraDef previewCamera(const Vec3d& domainOrigin, const Vec3d& domainSize, double aspect);

}  // namespace mb
