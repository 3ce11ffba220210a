#include "engine/mesh/tet_heat.h"

#include <cmath>

#include <Eigen/LU>

namespace mb {

namespace {
constexpr int kPair[4][4] = {{0, 1, 2, 3}, {1, 4, 5, 6}, {2, 5, 7, 8}, {3, 6, 8, 9}};
}  // namespace

void assembleTetHeat(const TetMesh& mesh, TetHeat& h) {
  const std::size_t n = mesh.nodeCount(), ne = mesh.tetCount();
  h.mass.assign(n, 0.0);
  h.diagonal.assign(n, 0.0);
  h.element.resize(ne);
  for (std::size_t e = 0; e < ne; ++e) {
    const auto& t = mesh.tets[e];
    const Vec3d x0 = mesh.nodeMaterial[t[0]].cast<double>();
    Eigen::Matrix3d D;
    for (int c = 0; c < 3; ++c) D.col(c) = mesh.nodeMaterial[t[c + 1]].cast<double>() - x0;
    const double V = std::abs(D.determinant()) / 6.0;
    // Gradients of the barycentric functions: rows of D^-1 for nodes 1..3, minus their sum for node 0.
    const Eigen::Matrix3d inv = D.inverse();
    Vec3d g[4];
    for (int a = 0; a < 3; ++a) g[a + 1] = inv.row(a).transpose();
    g[0] = -(g[1] + g[2] + g[3]);
    std::array<double, 10>& K = h.element[e];
    for (int a = 0; a < 4; ++a)
      for (int b = a; b < 4; ++b) K[std::size_t(kPair[a][b])] = V * g[a].dot(g[b]);
    for (int a = 0; a < 4; ++a) {
      h.mass[std::size_t(t[a])] += V / 4;
      h.diagonal[std::size_t(t[a])] += K[std::size_t(kPair[a][a])];
    }
  }
}

TetHeatStats stepTetHeat(const TetMesh& mesh, TetHeat& h, double alpha, const std::vector<float>& k,
                         const std::vector<float>& ambient, double dt, std::vector<float>& T, double tolerance,
                         int maxIterations) {
  TetHeatStats st;
  const std::size_t n = mesh.nodeCount();
  const bool exchange = !k.empty();
  auto rate = [&](std::size_t i) { return exchange ? double(k[i]) : 0.0; };
  // y = A x, A = M + dt alpha K + dt M diag(k).
  auto apply = [&](const std::vector<double>& x, std::vector<double>& y) {
    for (std::size_t i = 0; i < n; ++i) y[i] = h.mass[i] * (1.0 + dt * rate(i)) * x[i];
    if (alpha <= 0) return;
    const double s = dt * alpha;
    for (std::size_t e = 0; e < mesh.tetCount(); ++e) {
      const auto& t = mesh.tets[e];
      const auto& K = h.element[e];
      for (int a = 0; a < 4; ++a) {
        double acc = 0;
        for (int b = 0; b < 4; ++b) acc += K[std::size_t(kPair[a][b])] * x[std::size_t(t[b])];
        y[std::size_t(t[a])] += s * acc;
      }
    }
  };
  h.r.resize(n); h.z.resize(n); h.p.resize(n); h.q.resize(n); h.x.resize(n);
  double bnorm = 0;
  for (std::size_t i = 0; i < n; ++i) {
    h.x[i] = T[i];
    const double b = h.mass[i] * (T[i] + (exchange && k[i] > 0 ? dt * k[i] * ambient[i] : 0.0));
    h.r[i] = b;
    bnorm += b * b;
  }
  bnorm = std::sqrt(bnorm);
  if (bnorm == 0) return st;
  apply(h.x, h.q);
  double rr = 0;
  for (std::size_t i = 0; i < n; ++i) {
    h.r[i] -= h.q[i];
    rr += h.r[i] * h.r[i];
  }
  auto precondition = [&](std::size_t i) {
    return h.r[i] / (h.mass[i] * (1.0 + dt * rate(i)) + dt * std::max(alpha, 0.0) * h.diagonal[i]);
  };
  double rz = 0;
  for (std::size_t i = 0; i < n; ++i) {
    h.z[i] = precondition(i);
    h.p[i] = h.z[i];
    rz += h.r[i] * h.z[i];
  }
  st.residual = std::sqrt(rr) / bnorm;
  while (st.residual > tolerance && st.iterations < maxIterations) {
    apply(h.p, h.q);
    double pq = 0;
    for (std::size_t i = 0; i < n; ++i) pq += h.p[i] * h.q[i];
    const double a = rz / pq;
    rr = 0;
    for (std::size_t i = 0; i < n; ++i) {
      h.x[i] += a * h.p[i];
      h.r[i] -= a * h.q[i];
      rr += h.r[i] * h.r[i];
    }
    ++st.iterations;
    st.residual = std::sqrt(rr) / bnorm;
    if (st.residual <= tolerance) break;
    double rzNew = 0;
    for (std::size_t i = 0; i < n; ++i) {
      h.z[i] = precondition(i);
      rzNew += h.r[i] * h.z[i];
    }
    const double beta = rzNew / rz;
    rz = rzNew;
    for (std::size_t i = 0; i < n; ++i) h.p[i] = h.z[i] + beta * h.p[i];
  }
  for (std::size_t i = 0; i < n; ++i) T[i] = float(h.x[i]);
  return st;
}

}  // namespace mb
