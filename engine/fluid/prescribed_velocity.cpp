// Prescribed velocity fields of the validation cases (see prescribed_velocity.h).
#include "engine/fluid/prescribed_velocity.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

#include "engine/core/parallel.h"

namespace mb {
namespace {

constexpr double kPi = std::numbers::pi;

void resizeMac(const GridShape& g, Array3f& u, Array3f& v, Array3f& w) {
  u.resize(g.nx + 1, g.ny, g.nz);
  v.resize(g.nx, g.ny + 1, g.nz);
  w.resize(g.nx, g.ny, g.nz + 1);
}

/// sin^2(pi q) and sin(2 pi q) at the nodes (q = i h) and the cell centres (q = (i + 1/2) h) of one axis,
/// in unit coordinates: the factors every product of the fields is made of.
struct AxisTables {
  std::vector<double> s2Node, sinNode, s2Centre, sinCentre;
  AxisTables(int n, double h) : s2Node(n + 1), sinNode(n + 1), s2Centre(n), sinCentre(n) {
    for (int i = 0; i <= n; ++i) {
      const double q = i * h, s = std::sin(kPi * q);
      s2Node[i] = s * s;
      sinNode[i] = std::sin(2 * kPi * q);
    }
    for (int i = 0; i < n; ++i) {
      const double q = (i + 0.5) * h, s = std::sin(kPi * q);
      s2Centre[i] = s * s;
      sinCentre[i] = std::sin(2 * kPi * q);
    }
  }
};

/// body(k) for every k in [0, n), parallel over k (each k writes its own slab).
template <class F>
void forSlabs(int n, const F& body) {
  parallelBlocks(std::size_t(std::max(n, 0)), 1, [&](std::size_t b, std::size_t e) {
    for (std::size_t k = b; k < e; ++k) body(int(k));
  });
}

}  // namespace

Vec3d rigidRotationVelocity(const Vec3d& centre, const Vec3d& omega, const Vec3d& x) {
  return omega.cross(x - centre);
}

void fillRigidRotation(const GridShape& g, const Vec3d& centre, const Vec3d& omega, Array3f& u, Array3f& v,
                       Array3f& w) {
  resizeMac(g, u, v, w);
  forSlabs(g.nz + 1, [&](int k) {
    for (int j = 0; j <= g.ny; ++j)
      for (int i = 0; i <= g.nx; ++i) {
        if (k < g.nz && j < g.ny)
          u(i, j, k) = float(rigidRotationVelocity(centre, omega, g.origin + g.dx * Vec3d(i, j + 0.5, k + 0.5)).x());
        if (k < g.nz && i < g.nx)
          v(i, j, k) = float(rigidRotationVelocity(centre, omega, g.origin + g.dx * Vec3d(i + 0.5, j, k + 0.5)).y());
        if (j < g.ny && i < g.nx)
          w(i, j, k) = float(rigidRotationVelocity(centre, omega, g.origin + g.dx * Vec3d(i + 0.5, j + 0.5, k)).z());
      }
  });
}

Vec3d singleVortexVelocity(const Vec3d& q, double t, double period) {
  const double c = std::cos(kPi * t / period), sx = std::sin(kPi * q.x()), sy = std::sin(kPi * q.y());
  return Vec3d(-sx * sx * std::sin(2 * kPi * q.y()) * c, sy * sy * std::sin(2 * kPi * q.x()) * c, 0.0);
}

void fillSingleVortex(const GridShape& g, double t, double period, Array3f& u, Array3f& v, Array3f& w) {
  resizeMac(g, u, v, w);
  const double L = g.dx * g.nx, h = 1.0 / g.nx, c = std::cos(kPi * t / period);
  const AxisTables tx(g.nx, h), ty(g.ny, h);
  // psi at the z-edge (i, j): sin^2(pi x_i) sin^2(pi y_j) c / pi; u = -d psi/dy, v = d psi/dx as
  // differences over one cell: the exact averages of u over x-faces and of v over y-faces.
  const double scale = L * c / (kPi * h);
  forSlabs(g.nz, [&](int k) {
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i <= g.nx; ++i) u(i, j, k) = float(-scale * tx.s2Node[i] * (ty.s2Node[j + 1] - ty.s2Node[j]));
    for (int j = 0; j <= g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) v(i, j, k) = float(scale * ty.s2Node[j] * (tx.s2Node[i + 1] - tx.s2Node[i]));
  });
  std::fill(w.data.begin(), w.data.end(), 0.f);
}

Vec3d deformationVelocity(const Vec3d& q, double t, double period) {
  const double c = std::cos(kPi * t / period);
  const double sx = std::sin(kPi * q.x()), sy = std::sin(kPi * q.y()), sz = std::sin(kPi * q.z());
  const double s2x = std::sin(2 * kPi * q.x()), s2y = std::sin(2 * kPi * q.y()), s2z = std::sin(2 * kPi * q.z());
  return Vec3d(2 * sx * sx * s2y * s2z * c, -s2x * sy * sy * s2z * c, -s2x * s2y * sz * sz * c);
}

void fillDeformation(const GridShape& g, double t, double period, Array3f& u, Array3f& v, Array3f& w) {
  resizeMac(g, u, v, w);
  const double L = g.dx * g.nx, h = 1.0 / g.nx, c = std::cos(kPi * t / period);
  const AxisTables tx(g.nx, h), ty(g.ny, h), tz(g.nz, h);
  // A_z on the z-edge (i, j, k+1/2) = sx2(i) sy2(j) sin2z(k+1/2) c/pi, A_y on the y-edge (i, j+1/2, k) =
  // -sx2(i) sin2y(j+1/2) sz2(k) c/pi. u = dAz/dy - dAy/dz, v = -dAz/dx, w = dAy/dx, each a difference of
  // two edges of the face over one cell.
  const double scale = L * c / (kPi * h);
  auto Az = [&](int i, int j, int k) { return tx.s2Node[i] * ty.s2Node[j] * tz.sinCentre[k]; };
  auto Ay = [&](int i, int j, int k) { return -tx.s2Node[i] * ty.sinCentre[j] * tz.s2Node[k]; };
  forSlabs(g.nz + 1, [&](int k) {
    for (int j = 0; j <= g.ny; ++j)
      for (int i = 0; i <= g.nx; ++i) {
        if (k < g.nz && j < g.ny)
          u(i, j, k) = float(scale * ((Az(i, j + 1, k) - Az(i, j, k)) - (Ay(i, j, k + 1) - Ay(i, j, k))));
        if (k < g.nz && i < g.nx) v(i, j, k) = float(-scale * (Az(i + 1, j, k) - Az(i, j, k)));
        if (j < g.ny && i < g.nx) w(i, j, k) = float(scale * (Ay(i + 1, j, k) - Ay(i, j, k)));
      }
  });
}

double maxMacDivergence(const GridShape& g, const Array3f& u, const Array3f& v, const Array3f& w) {
  return deterministicReduce<double>(
      std::size_t(g.nz), 1, 0.0,
      [&](std::size_t k0, std::size_t k1) {
        double m = 0;
        for (int k = int(k0); k < int(k1); ++k)
          for (int j = 0; j < g.ny; ++j)
            for (int i = 0; i < g.nx; ++i) {
              const double d = (double(u(i + 1, j, k)) - u(i, j, k)) + (double(v(i, j + 1, k)) - v(i, j, k)) +
                               (double(w(i, j, k + 1)) - w(i, j, k));
              m = std::max(m, std::abs(d) / g.dx);
            }
        return m;
      },
      [](double a, double b) { return std::max(a, b); });
}

}  // namespace mb
