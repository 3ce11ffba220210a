// Thin shell dynamics: corotated membrane, dihedral bending, backward Euler with PCG, then collisions.
// References: Baraff and Witkin 1998 (implicit cloth, constraint filtering of pinned vertices);
// Bridson, Marino, Fedkiw 2003 and Grinspun et al. 2003 (bending on dihedral angles); Bridson,
// Fedkiw, Anderson 2002 (collisions, see collision.cpp).
#include "engine/dynamics/cloth.h"

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <tuple>

#include "engine/core/parallel.h"

namespace mb {

namespace {

using Mat32 = Eigen::Matrix<double, 3, 2>;

// Corotated membrane of one triangle (plane stress): psi = mu |F - R|^2 + lambda/2 (tr S - 2)^2 with
// F = R S the polar decomposition of the 3x2 deformation gradient. For 2x2 C = F^T F the square root
// is S = (C + sqrt(det C) I) / sqrt(tr C + 2 sqrt(det C)), so R = F S^-1 in closed form. The first
// Piola stress is P = 2 mu (F - R) + lambda (tr S - 2) R (d|F - R(F)|^2/dF = 2 (F - R), d tr S/dF = R).
struct MembraneEval {
  double energy = 0;
  std::array<Vec3d, 3> force;  // -A dpsi/dx_a = -A P g_a
  Mat32 R;                     // rotation of the polar decomposition, for the stiffness
  Eigen::Matrix2d S2;          // second Piola-Kirchhoff stress, eigenvalues clamped at >= 0
};

Mat32 rotationFallback(const Mat32& F) {
  // Degenerate (collapsed) triangle: an orthonormal pair from Gram-Schmidt on the longer column.
  Mat32 R;
  Vec3d a = F.col(0), b = F.col(1);
  const bool swap = b.squaredNorm() > a.squaredNorm();
  if (swap) std::swap(a, b);
  if (a.squaredNorm() < 1e-300) {
    R.col(0) = Vec3d::UnitX();
    R.col(1) = Vec3d::UnitY();
    return R;
  }
  const Vec3d q0 = a.normalized();
  Vec3d q1 = b - b.dot(q0) * q0;
  if (q1.squaredNorm() < 1e-24 * a.squaredNorm()) {
    q1 = q0.cross(std::abs(q0.x()) < 0.9 ? Vec3d::UnitX() : Vec3d::UnitY());
  }
  q1.normalize();
  R.col(swap ? 1 : 0) = q0;
  R.col(swap ? 0 : 1) = q1;
  return R;
}

MembraneEval evalMembrane(const Vec3d& x0, const Vec3d& x1, const Vec3d& x2, const std::array<Vec2d, 3>& g,
                          double area, double mu, double lambda) {
  Mat32 F = x0 * g[0].transpose() + x1 * g[1].transpose() + x2 * g[2].transpose();
  const Eigen::Matrix2d C = F.transpose() * F;
  const double trC = C.trace();
  const double s = std::sqrt(std::max(C.determinant(), 0.0));
  const double trS = std::sqrt(trC + 2 * s);
  MembraneEval e;
  e.S2.setZero();
  if (s > 1e-12 * trC && trS > 0) {
    const Eigen::Matrix2d S = (C + s * Eigen::Matrix2d::Identity()) / trS;
    Eigen::Matrix2d Sinv;
    Sinv << S(1, 1), -S(0, 1), -S(1, 0), S(0, 0);
    e.R = F * (Sinv / s);  // det S = sqrt(det C) = s
    // P = R T with the Biot stress T = 2 mu (S - I) + lambda (tr S - 2) I, so S2 = S^-1 T shares S's
    // eigenvectors, eigenvalues t_i / s_i. Only tension is kept (clamped at 0) for the geometric
    // stiffness, which keeps the step's matrix positive definite.
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig;
    eig.computeDirect(S);
    const Vec2d si = eig.eigenvalues();
    Vec2d ti;
    for (int k = 0; k < 2; ++k)
      ti[k] = si[k] > 0 ? std::max(0.0, (2 * mu * (si[k] - 1) + lambda * (trS - 2)) / si[k]) : 0.0;
    e.S2 = eig.eigenvectors() * ti.asDiagonal() * eig.eigenvectors().transpose();
  } else {
    e.R = rotationFallback(F);
  }
  e.energy = area * (mu * (trC - 2 * trS + 2) + 0.5 * lambda * (trS - 2) * (trS - 2));
  const Mat32 P = 2 * mu * (F - e.R) + lambda * (trS - 2) * e.R;
  for (int a = 0; a < 3; ++a) e.force[a] = -area * (P * g[a]);
  return e;
}

void lame(const ClothParams& p, double& mu, double& lambda) {
  const double E = p.stretchStiffness, nu = p.poissonRatio;
  mu = E / (2 * (1 + nu));
  lambda = E * nu / (1 - nu * nu);  // plane stress
}

}  // namespace

double dihedralAngle(const Vec3d& e0, const Vec3d& e1, const Vec3d& a, const Vec3d& b, std::array<Vec3d, 4>* grad) {
  const Vec3d e = e1 - e0;
  const Vec3d nA = e.cross(a - e0), nB = (e0 - e1).cross(b - e1);
  const double len = e.norm();
  if (len == 0) {
    if (grad) grad->fill(Vec3d::Zero());
    return 0;
  }
  const Vec3d eh = e / len;
  const double theta = std::atan2(nA.cross(nB).dot(eh), nA.dot(nB));
  if (grad) {
    // Bridson, Marino, Fedkiw 2003 section 4: the four modes u1..u4 of the bending force are the
    // gradient of the dihedral angle (here with the sign of this angle convention).
    const double a2 = nA.squaredNorm(), b2 = nB.squaredNorm();
    if (a2 == 0 || b2 == 0) {
      grad->fill(Vec3d::Zero());
    } else {
      const Vec3d qA = nA / a2, qB = nB / b2;
      (*grad)[2] = -len * qA;
      (*grad)[3] = -len * qB;
      (*grad)[0] = -((a - e1).dot(eh) * qA + (b - e1).dot(eh) * qB);
      (*grad)[1] = (a - e0).dot(eh) * qA + (b - e0).dot(eh) * qB;
    }
  }
  return theta;
}

ClothBody makeClothBody(const std::vector<Vec3d>& rest, const std::vector<std::array<int, 3>>& tris, double density) {
  ClothBody b;
  const std::size_t n = rest.size();
  b.x = rest;
  b.v.assign(n, Vec3d::Zero());
  b.mass.assign(n, 0.0);
  b.pinned.assign(n, 0);
  b.tris = tris;
  b.restArea.resize(tris.size());
  b.restGrad.resize(tris.size());
  for (std::size_t t = 0; t < tris.size(); ++t) {
    const Vec3d X0 = rest[tris[t][0]], d1 = rest[tris[t][1]] - X0, d2 = rest[tris[t][2]] - X0;
    // Rest shape in the triangle's own plane: Dm = [X1 - X0, X2 - X0] in an orthonormal frame.
    const Vec3d u = d1.normalized();
    const Vec3d nrm = d1.cross(d2);
    const Vec3d w = nrm.normalized().cross(u);
    Eigen::Matrix2d Dm;
    Dm << d1.norm(), d2.dot(u), 0.0, d2.dot(w);
    const Eigen::Matrix2d D = Dm.inverse();
    b.restArea[t] = 0.5 * nrm.norm();
    b.restGrad[t][1] = D.row(0).transpose();
    b.restGrad[t][2] = D.row(1).transpose();
    b.restGrad[t][0] = -(b.restGrad[t][1] + b.restGrad[t][2]);
    for (int k = 0; k < 3; ++k) b.mass[tris[t][k]] += density * b.restArea[t] / 3.0;
  }
  // Interior edges: two triangles sharing an edge give one bending element (e0, e1, a, b).
  std::vector<std::tuple<int, int, int, int>> half;  // (min, max, opposite, triangle)
  half.reserve(tris.size() * 3);
  for (std::size_t t = 0; t < tris.size(); ++t)
    for (int k = 0; k < 3; ++k) {
      const int p = tris[t][k], q = tris[t][(k + 1) % 3], o = tris[t][(k + 2) % 3];
      half.emplace_back(std::min(p, q), std::max(p, q), o, int(t));
    }
  std::sort(half.begin(), half.end(), [](const auto& l, const auto& r) {
    return std::tie(std::get<0>(l), std::get<1>(l), std::get<3>(l)) <
           std::tie(std::get<0>(r), std::get<1>(r), std::get<3>(r));
  });
  for (std::size_t i = 0; i < half.size();) {
    std::size_t j = i + 1;
    while (j < half.size() && std::get<0>(half[j]) == std::get<0>(half[i]) && std::get<1>(half[j]) == std::get<1>(half[i])) ++j;
    if (j - i == 2) {  // manifold interior edge (boundary edges have one, non-manifold more)
      const std::array<int, 4> be{std::get<0>(half[i]), std::get<1>(half[i]), std::get<2>(half[i]), std::get<2>(half[i + 1])};
      b.bendingEdges.push_back(be);
      const double A1 = b.restArea[std::get<3>(half[i])], A2 = b.restArea[std::get<3>(half[i + 1])];
      const double e2 = (rest[be[1]] - rest[be[0]]).squaredNorm();
      b.bendRestAngle.push_back(dihedralAngle(rest[be[0]], rest[be[1]], rest[be[2]], rest[be[3]]));
      // Grinspun et al. 2003: (theta - theta0)^2 |e| / h_e with h_e = (A1 + A2) / (3 |e|).
      b.bendWeight.push_back(A1 + A2 > 0 ? 3 * e2 / (A1 + A2) : 0.0);
    }
    i = j;
  }
  b.edges = triangleEdges(tris);
  return b;
}

ClothBody makeClothFromShell(const TriMesh& mesh, const Vec3d& center, const Vec3d& uAxis, const Vec3d& vAxis,
                             double density) {
  std::vector<Vec3d> rest(mesh.nodeCount());
  for (std::size_t i = 0; i < rest.size(); ++i)
    rest[i] = center + uAxis * double(mesh.nodeMaterial[i].x()) + vAxis * double(mesh.nodeMaterial[i].y());
  return makeClothBody(rest, mesh.tris, density);
}

int pinVerticesNear(ClothBody& body, const Vec3d& point, double radius) {
  int c = 0;
  for (std::size_t i = 0; i < body.x.size(); ++i)
    if ((body.x[i] - point).norm() <= radius) {
      body.pinned[i] = 1;
      body.v[i] = Vec3d::Zero();
      ++c;
    }
  return c;
}

ClothEnergy clothEnergy(const ClothBody& b, const ClothParams& p) {
  double mu, lambda;
  lame(p, mu, lambda);
  ClothEnergy E;
  for (std::size_t i = 0; i < b.x.size(); ++i) {
    E.kinetic += 0.5 * b.mass[i] * b.v[i].squaredNorm();
    E.gravity -= b.mass[i] * p.gravity.dot(b.x[i]);
  }
  for (std::size_t t = 0; t < b.tris.size(); ++t) {
    const auto& tr = b.tris[t];
    E.membrane += evalMembrane(b.x[tr[0]], b.x[tr[1]], b.x[tr[2]], b.restGrad[t], b.restArea[t], mu, lambda).energy;
  }
  for (std::size_t e = 0; e < b.bendingEdges.size(); ++e) {
    const auto& be = b.bendingEdges[e];
    const double d = dihedralAngle(b.x[be[0]], b.x[be[1]], b.x[be[2]], b.x[be[3]]) - b.bendRestAngle[e];
    E.bending += 0.5 * p.bendingStiffness * b.bendWeight[e] * d * d;
  }
  return E;
}

namespace {

// The block pattern of the stiffness and the vertex-to-element lists: once per topology.
void buildPattern(const ClothBody& b, ClothWorkspace& ws) {
  const std::size_t n = b.x.size();
  ws.vertices = n;
  ws.triangles = b.tris.size();
  ws.bends = b.bendingEdges.size();
  std::vector<std::tuple<int, int, std::int64_t>> entries;
  entries.reserve(b.tris.size() * 9 + b.bendingEdges.size() * 16);
  for (std::size_t t = 0; t < b.tris.size(); ++t)
    for (int a = 0; a < 3; ++a)
      for (int c = 0; c < 3; ++c)
        entries.emplace_back(b.tris[t][a], b.tris[t][c], (std::int64_t(t) * 16 + a * 4 + c) * 2);
  for (std::size_t e = 0; e < b.bendingEdges.size(); ++e)
    for (int a = 0; a < 4; ++a)
      for (int c = 0; c < 4; ++c)
        entries.emplace_back(b.bendingEdges[e][a], b.bendingEdges[e][c], (std::int64_t(e) * 16 + a * 4 + c) * 2 + 1);
  std::sort(entries.begin(), entries.end());
  ws.rowStart.assign(n + 1, 0);
  ws.col.clear();
  ws.contribStart.clear();
  ws.contrib.clear();
  ws.contrib.reserve(entries.size());
  for (std::size_t i = 0; i < entries.size(); ++i) {
    const auto [r, c, code] = entries[i];
    if (i == 0 || r != std::get<0>(entries[i - 1]) || c != std::get<1>(entries[i - 1])) {
      ws.col.push_back(c);
      ws.contribStart.push_back(int(ws.contrib.size()));
      ws.rowStart[r + 1]++;
    }
    ws.contrib.push_back(code);
  }
  ws.contribStart.push_back(int(ws.contrib.size()));
  for (std::size_t i = 0; i < n; ++i) ws.rowStart[i + 1] += ws.rowStart[i];
  // Rows with no element (isolated vertices) must still hold their diagonal: add it if missing.
  for (std::size_t i = 0; i < n; ++i)
    if (ws.rowStart[i] == ws.rowStart[i + 1]) {
      // An isolated vertex only has mass; insert an empty diagonal block.
      ws.col.insert(ws.col.begin() + ws.rowStart[i], int(i));
      ws.contribStart.insert(ws.contribStart.begin() + ws.rowStart[i], ws.contribStart[ws.rowStart[i]]);
      for (std::size_t k = i + 1; k <= n; ++k) ws.rowStart[k]++;
    }
  ws.A.assign(ws.col.size() * 9 + 3, 0.0f);
  // The pattern is symmetric (elements couple their vertices both ways): find each block's transpose.
  ws.transposeOf.assign(ws.col.size(), -1);
  for (std::size_t i = 0; i < n; ++i)
    for (int k = ws.rowStart[i]; k < ws.rowStart[i + 1]; ++k) {
      const int j = ws.col[std::size_t(k)];
      const auto first = ws.col.begin() + ws.rowStart[std::size_t(j)], last = ws.col.begin() + ws.rowStart[std::size_t(j) + 1];
      ws.transposeOf[std::size_t(k)] = int(std::lower_bound(first, last, int(i)) - ws.col.begin());
    }
  auto incidence = [n](std::size_t count, int per, auto vertexOf, std::vector<int>& start, std::vector<int>& elem) {
    start.assign(n + 1, 0);
    for (std::size_t e = 0; e < count; ++e)
      for (int a = 0; a < per; ++a) start[vertexOf(e, a) + 1]++;
    for (std::size_t i = 0; i < n; ++i) start[i + 1] += start[i];
    elem.resize(start[n]);
    std::vector<int> cur(start.begin(), start.end() - 1);
    for (std::size_t e = 0; e < count; ++e)
      for (int a = 0; a < per; ++a) elem[cur[vertexOf(e, a)]++] = int(e) * per + a;
  };
  incidence(b.tris.size(), 3, [&](std::size_t e, int a) { return b.tris[e][a]; }, ws.vtStart, ws.vtElem);
  incidence(b.bendingEdges.size(), 4, [&](std::size_t e, int a) { return b.bendingEdges[e][a]; }, ws.vbStart, ws.vbElem);
}

// Per-element forces and stiffness data, gathered to vertices (fixed order: deterministic).
void computeForces(const ClothBody& b, const ClothParams& p, ClothWorkspace& ws, bool withGravity) {
  double mu, lambda;
  lame(p, mu, lambda);
  const std::size_t nt = b.tris.size(), nb = b.bendingEdges.size(), n = b.x.size();
  ws.triForce.resize(nt);
  ws.triR.resize(nt);
  ws.triS2.resize(nt);
  parallelBlocks(nt, p.grain, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t t = lo; t < hi; ++t) {
      const auto& tr = b.tris[t];
      const MembraneEval e = evalMembrane(b.x[tr[0]], b.x[tr[1]], b.x[tr[2]], b.restGrad[t], b.restArea[t], mu, lambda);
      ws.triForce[t] = e.force;
      ws.triR[t] = e.R;
      ws.triS2[t] = e.S2;
    }
  });
  ws.bendForce.resize(nb);
  ws.bendRoot.resize(nb);
  parallelBlocks(nb, p.grain, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t e = lo; e < hi; ++e) {
      const auto& be = b.bendingEdges[e];
      std::array<Vec3d, 4> g;
      const double th = dihedralAngle(b.x[be[0]], b.x[be[1]], b.x[be[2]], b.x[be[3]], &g);
      const double c = p.bendingStiffness * b.bendWeight[e];
      // E = c/2 (theta - theta0)^2: force -c (theta - theta0) grad theta.
      const double s = -c * (th - b.bendRestAngle[e]);
      for (int a = 0; a < 4; ++a) ws.bendForce[e][a] = s * g[a];
      const double root = std::sqrt(c);
      for (int a = 0; a < 4; ++a) ws.bendRoot[e][a] = (root * g[a]).cast<float>();
    }
  });
  ws.force.resize(n);
  parallelBlocks(n, p.grain, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t i = lo; i < hi; ++i) {
      Vec3d f = withGravity ? Vec3d(b.mass[i] * p.gravity) : Vec3d::Zero();
      for (int k = ws.vtStart[i]; k < ws.vtStart[i + 1]; ++k) f += ws.triForce[ws.vtElem[k] / 3][ws.vtElem[k] % 3];
      for (int k = ws.vbStart[i]; k < ws.vbStart[i + 1]; ++k) f += ws.bendForce[ws.vbElem[k] / 4][ws.vbElem[k] % 4];
      ws.force[i] = f;
    }
  });
}

// Positive semidefinite stiffness blocks. Membrane: the linear elasticity of the small strain
// eps = sym(R^T dF) about the current rotation R (so rigid rotations and out-of-plane motion cost
// nothing, unlike a Hessian with R frozen, which resists both at full stiffness and damps a swinging
// sheet to a crawl), plus the geometric stiffness of the tension, dF S2 dF^T with S2 clamped:
//   A R [mu ((g_a . g_b) I + g_b g_a^T) + lambda g_a g_b^T] R^T + A (g_a^T S2 g_b) I.
// Bending (Gauss-Newton): c grad_a theta grad_b theta^T.
Eigen::Matrix3d stiffnessBlock(const ClothBody& b, const ClothWorkspace& ws, int k, double mu, double lambda) {
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  for (int c = ws.contribStart[k]; c < ws.contribStart[k + 1]; ++c) {
    const std::int64_t code = ws.contrib[c], idx = code >> 1;
    const std::size_t e = std::size_t(idx / 16);
    const int a = int(idx / 4 % 4), bb = int(idx % 4);
    if (code & 1) {
      H.noalias() += (ws.bendRoot[e][a] * ws.bendRoot[e][bb].transpose()).cast<double>();
    } else {
      // R K R^T with K = mu ((g_a . g_b) I + g_b g_a^T) + lambda g_a g_b^T, expanded with r_a = R g_a.
      const double A = b.restArea[e];
      const Vec2d& ga = b.restGrad[e][a];
      const Vec2d& gb = b.restGrad[e][bb];
      const Eigen::Matrix<double, 3, 2>& R = ws.triR[e];
      const Vec3d ra = R * ga, rb = R * gb;
      H.noalias() += (A * mu * ga.dot(gb)) * (R * R.transpose());
      H.noalias() += (A * mu) * rb * ra.transpose() + (A * lambda) * ra * rb.transpose();
      H.diagonal().array() += A * ga.dot(ws.triS2[e] * gb);
    }
  }
  return H;
}

inline Eigen::Map<Eigen::Matrix3f> blockOf(ClothWorkspace& ws, std::size_t k) { return Eigen::Map<Eigen::Matrix3f>(ws.A.data() + 9 * k); }

// y = A x over the rows in fixed blocks, x given in single precision as xf; returns the deterministic
// block sum of x . y (CG's p . Ap). A row's sum is three four-wide multiply-adds per block (SIMD on any
// x86-64; the blocks are stored unpadded, 36 bytes, as the product is bound by memory), accumulated in
// single precision: the product
// is accurate to ~1e-7 |A| |x|, far below the 1e-3..1e-5 tolerances of the solve.
double applySystemDot(const ClothWorkspace& ws, std::size_t grain, const std::vector<Vec3d>& x,
                      const std::vector<Eigen::Vector4f>& xf, std::vector<Vec3d>& y) {
  return deterministicSum(x.size(), grain, [&](std::size_t lo, std::size_t hi) {
    double s = 0;
    for (std::size_t i = lo; i < hi; ++i) {
      using Column = Eigen::Map<const Eigen::Vector4f, Eigen::Unaligned>;
      Eigen::Vector4f acc = Eigen::Vector4f::Zero();  // lane 3 sums the next column's first entries: unused
      for (int k = ws.rowStart[i]; k < ws.rowStart[i + 1]; ++k) {
        const float* m = ws.A.data() + 9 * std::size_t(k);
        const Eigen::Vector4f& xv = xf[std::size_t(ws.col[std::size_t(k)])];
        acc += Column(m) * xv[0] + Column(m + 3) * xv[1] + Column(m + 6) * xv[2];
      }
      const Vec3d a = acc.head<3>().cast<double>();
      y[i] = a;
      s += x[i].dot(a);
    }
    return s;
  });
}

// The linear system of the step: the blocks A_ij = (1 + dt alpha) m_i delta_ij I + (dt^2 + dt beta) H_ij
// in single precision, with the Baraff-Witkin filter applied once here (pinned rows and columns zero:
// those dv stay 0), the block-Jacobi inverses of A_ii, and the right-hand side
// dt (f - (dt + beta) H v - alpha M v). H is symmetric: one pass computes the blocks on and above the
// diagonal, with their parts of H v in double (single-precision membrane blocks would perturb the
// forces by ~1e-7 K |v|, more than the solve's tolerance for a fast sheet); a second fills the blocks
// below from their transposes and adds their parts of H v.
void assembleSystem(const ClothBody& b, const ClothParams& p, double dt, ClothWorkspace& ws) {
  double mu, lambda;
  lame(p, mu, lambda);
  const double alpha = p.massDamping, beta = p.stiffnessDamping;
  const double diagScale = 1 + dt * alpha, hScale = dt * dt + dt * beta;
  const std::size_t n = b.x.size(), grain = p.grain / 4 + 1;
  ws.HvUpper.resize(ws.col.size());
  parallelBlocks(n, grain, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t i = lo; i < hi; ++i) {
      const bool pinnedRow = b.pinned[i] != 0;
      ws.precond[i].setZero();
      Vec3d Hv = Vec3d::Zero();  // this row's sum over the blocks on and above the diagonal
      for (int k = ws.rowStart[i]; k < ws.rowStart[i + 1]; ++k) {
        const int j = ws.col[k];
        if (j < int(i)) continue;
        if (pinnedRow || b.pinned[j]) {
          blockOf(ws, k).setZero();
          ws.HvUpper[k].setZero();
          continue;
        }
        const Eigen::Matrix3d H = stiffnessBlock(b, ws, k, mu, lambda);
        Hv.noalias() += H * b.v[j];
        ws.HvUpper[k].noalias() = H.transpose() * b.v[i];
        Eigen::Matrix3d Aij = hScale * H;
        if (j == int(i)) {
          Aij.diagonal().array() += diagScale * b.mass[i];
          ws.precond[i] = Aij.inverse().cast<float>();
        }
        blockOf(ws, k) = Aij.cast<float>();
      }
      ws.rhs[i] = Hv;
    }
  });
  parallelBlocks(n, grain, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t i = lo; i < hi; ++i) {
      Vec3d Hv = ws.rhs[i];
      for (int k = ws.rowStart[i]; k < ws.rowStart[i + 1]; ++k)
        if (ws.col[k] < int(i)) {
          const std::size_t t = std::size_t(ws.transposeOf[std::size_t(k)]);
          blockOf(ws, k) = blockOf(ws, t).transpose();
          Hv += ws.HvUpper[t];
        }
      ws.rhs[i] = b.pinned[i] ? Vec3d::Zero() : Vec3d(dt * (ws.force[i] - (dt + beta) * Hv - alpha * b.mass[i] * b.v[i]));
    }
  });
}


// Multilevel additive preconditioner (an additive Schwarz method with two coarse spaces, Toselli and
// Widlund 2005 ch. 3): z = D^-1 r + P1 D1^-1 P1^T r + P2 (P2^T A P2)^-1 P2^T r, with D the 3x3 diagonal
// blocks of A, P1 the piecewise-constant prolongation of vertex aggregates of ~13 vertices (the
// tentative prolongator of smoothed aggregation, Vanek, Mandel and Brezina 1996, with the three
// translations as near kernel) and D1 the diagonal blocks of P1^T A P1, and P2 the same for aggregates
// of those aggregates (~100 vertices), whose Galerkin matrix is factored directly every step. Block
// Jacobi alone leaves the smooth modes, where the mass outweighs dt^2 K, at eigenvalues near
// m / (m + dt^2 K_ii), about 1/400 for the 37K-triangle bench sheet: 80 iterations to 1e-3. An exact
// solve on the first aggregates takes 35 but its factorization (3267 unknowns) costs a serial 12 ms
// every step; the second level alone factors in 0.5 ms and needs 61; with the first level's block
// Jacobi term, 47.
//
// Aggregates (Vanek et al.'s greedy phases over the matrix graph, in vertex order: deterministic): a
// free vertex whose neighbours are all free roots an aggregate of itself and them; the vertices left
// join the aggregate of their first aggregated neighbour; any still left root aggregates of their own.
// Pinned vertices (zero rows and columns of A) belong to none. The coarse aggregates apply the same
// phases to the graph of the first ones.
// Vanek et al.'s greedy phases on a graph (CSR, neighbours may include the node itself); agg holds -1
// for excluded nodes and -2 for the rest on entry, the aggregate of each node on return. Returns the count.
int greedyAggregates(const std::vector<int>& start, const std::vector<int>& adj, std::vector<int>& agg) {
  constexpr int kFree = -2;
  const std::size_t n = agg.size();
  int count = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (agg[i] != kFree) continue;
    bool free = true;
    for (int k = start[i]; k < start[i + 1] && free; ++k) free = agg[std::size_t(adj[std::size_t(k)])] < 0;
    if (!free) continue;
    for (int k = start[i]; k < start[i + 1]; ++k)
      if (agg[std::size_t(adj[std::size_t(k)])] == kFree) agg[std::size_t(adj[std::size_t(k)])] = count;
    agg[i] = count++;
  }
  const std::vector<int> rooted = agg;
  for (std::size_t i = 0; i < n; ++i) {
    if (rooted[i] != kFree) continue;
    for (int k = start[i]; k < start[i + 1]; ++k)
      if (rooted[std::size_t(adj[std::size_t(k)])] >= 0) {
        agg[i] = rooted[std::size_t(adj[std::size_t(k)])];
        break;
      }
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (agg[i] != kFree) continue;
    for (int k = start[i]; k < start[i + 1]; ++k)
      if (agg[std::size_t(adj[std::size_t(k)])] == kFree) agg[std::size_t(adj[std::size_t(k)])] = count;
    agg[i] = count++;
  }
  return count;
}

void buildAggregates(const ClothBody& b, ClothWorkspace& ws) {
  const std::size_t n = b.x.size();
  ws.aggPinned = b.pinned;
  ws.aggOf.assign(n, -2);
  for (std::size_t i = 0; i < n; ++i)
    if (b.pinned[i]) ws.aggOf[i] = -1;
  int count = greedyAggregates(ws.rowStart, ws.col, ws.aggOf);
  ws.midOf = ws.aggOf;
  const int midCount = count;
  {
    std::vector<std::array<int, 2>> links;
    links.reserve(ws.col.size());
    for (std::size_t i = 0; i < n; ++i)
      for (int k = ws.rowStart[i]; k < ws.rowStart[i + 1]; ++k)
        if (ws.aggOf[i] >= 0 && ws.aggOf[std::size_t(ws.col[std::size_t(k)])] >= 0)
          links.push_back({ws.aggOf[i], ws.aggOf[std::size_t(ws.col[std::size_t(k)])]});
    std::sort(links.begin(), links.end());
    links.erase(std::unique(links.begin(), links.end()), links.end());
    std::vector<int> start(std::size_t(count) + 1, 0), adj(links.size());
    for (std::size_t l = 0; l < links.size(); ++l) {
      start[std::size_t(links[l][0]) + 1]++;
      adj[l] = links[l][1];
    }
    for (int a = 0; a < count; ++a) start[std::size_t(a) + 1] += start[std::size_t(a)];
    std::vector<int> up(std::size_t(count), -2);
    count = greedyAggregates(start, adj, up);
    for (int& a : ws.aggOf)
      if (a >= 0) a = up[std::size_t(a)];
  }
  auto members = [n](const std::vector<int>& of, int groups, std::vector<int>& start, std::vector<int>& member) {
    start.assign(std::size_t(groups) + 1, 0);
    for (std::size_t i = 0; i < n; ++i)
      if (of[i] >= 0) start[std::size_t(of[i]) + 1]++;
    for (int a = 0; a < groups; ++a) start[std::size_t(a) + 1] += start[std::size_t(a)];
    member.resize(std::size_t(start.back()));
    std::vector<int> cur(start.begin(), start.end() - 1);
    for (std::size_t i = 0; i < n; ++i)
      if (of[i] >= 0) member[std::size_t(cur[std::size_t(of[i])]++)] = int(i);
  };
  members(ws.midOf, midCount, ws.midStart, ws.midMember);
  ws.midUp.resize(std::size_t(midCount));
  for (int c = 0; c < midCount; ++c) ws.midUp[std::size_t(c)] = ws.aggOf[std::size_t(ws.midMember[std::size_t(ws.midStart[std::size_t(c)])])];
  ws.midInverse.resize(std::size_t(midCount));
  ws.midSum.resize(std::size_t(midCount));
  members(ws.aggOf, count, ws.aggStart, ws.aggMember);
  // The coarse matrix's lower blocks (I >= J) and the fine blocks A_ij (i in I, j in J) each one sums,
  // in column-major order of the coarse blocks as CHOLMOD takes them.
  std::vector<std::array<int, 3>> triples;  // (J, I, fine block)
  triples.reserve(ws.col.size() / 2 + n);
  for (std::size_t i = 0; i < n; ++i) {
    const int I = ws.aggOf[i];
    if (I < 0) continue;
    for (int k = ws.rowStart[i]; k < ws.rowStart[i + 1]; ++k) {
      const int J = ws.aggOf[ws.col[k]];
      if (J >= 0 && I >= J) triples.push_back({J, I, k});
    }
  }
  std::sort(triples.begin(), triples.end());
  ws.coarseBlock.clear();
  ws.coarseStart.clear();
  ws.coarseFine.resize(triples.size());
  for (std::size_t t = 0; t < triples.size(); ++t) {
    if (t == 0 || triples[t][0] != triples[t - 1][0] || triples[t][1] != triples[t - 1][1]) {
      ws.coarseBlock.push_back({triples[t][1], triples[t][0]});
      ws.coarseStart.push_back(int(t));
    }
    ws.coarseFine[t] = triples[t][2];
  }
  ws.coarseStart.push_back(int(triples.size()));
  if (!ws.coarse) ws.coarse = std::make_unique<CholmodSolver>();
}

// The Galerkin coarse matrix P^T A P of this step's A (block sums), factored; false if it is not
// positive definite (CG then runs with block Jacobi alone).
bool factorCoarse(const ClothParams& p, ClothWorkspace& ws) {
  const std::size_t nb = ws.coarseBlock.size();
  if (nb == 0) return false;
  ws.coarseEntries.resize(nb * 9);
  parallelBlocks(nb, p.grain, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t c = lo; c < hi; ++c) {
      Eigen::Matrix3d S = Eigen::Matrix3d::Zero();
      for (int f = ws.coarseStart[c]; f < ws.coarseStart[c + 1]; ++f) S += blockOf(ws, std::size_t(ws.coarseFine[std::size_t(f)])).cast<double>();
      const int I = ws.coarseBlock[c][0], J = ws.coarseBlock[c][1];
      for (int r = 0; r < 3; ++r)
        for (int q = 0; q < 3; ++q)  // diagonal blocks: the upper entries go in as zeros (CHOLMOD reads the lower)
          ws.coarseEntries[c * 9 + std::size_t(r * 3 + q)] = {3 * I + r, 3 * J + q, (I > J || r >= q) ? S(r, q) : 0.0};
    }
  });
  parallelBlocks(ws.midInverse.size(), p.grain, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t c = lo; c < hi; ++c) {
      Eigen::Matrix3d S = Eigen::Matrix3d::Zero();
      for (int m = ws.midStart[c]; m < ws.midStart[c + 1]; ++m) {
        const std::size_t i = std::size_t(ws.midMember[std::size_t(m)]);
        for (int k = ws.rowStart[i]; k < ws.rowStart[i + 1]; ++k)
          if (ws.midOf[std::size_t(ws.col[std::size_t(k)])] == int(c)) S += blockOf(ws, std::size_t(k)).cast<double>();
      }
      ws.midInverse[c] = S.inverse();
    }
  });
  const int dofs = 3 * (int(ws.aggStart.size()) - 1);
  ws.coarseRhs.resize(std::size_t(dofs));
  ws.coarseSol.resize(std::size_t(dofs));
  return ws.coarse->factor(dofs, ws.coarseEntries);
}

}  // namespace

void clothElasticForces(const ClothBody& body, const ClothParams& params, std::vector<Vec3d>& force) {
  ClothWorkspace ws;
  buildPattern(body, ws);
  computeForces(body, params, ws, false);
  force = ws.force;
}

void prepareClothWorkspace(const ClothBody& b, ClothWorkspace& ws) {
  const std::size_t n = b.x.size();
  // A remesh (burning shells lose triangles) changes the topology: rebuild the pattern, drop the
  // warm start. Comparing the triangle list catches a new mesh with the same counts too.
  if (ws.vertices != n || ws.bends != b.bendingEdges.size() || ws.rowStart.size() != n + 1 || ws.patternTris != b.tris) {
    buildPattern(b, ws);
    ws.patternTris = b.tris;
    ws.dv.clear();
    ws.aggOf.clear();
  }
  if (ws.aggOf.size() != n || ws.aggPinned != b.pinned) buildAggregates(b, ws);
}

ClothStepStats stepCloth(ClothBody& b, const ClothParams& p, const std::vector<ShapeDef>& obstacles, double dt,
                         ClothWorkspace& ws) {
  ClothStepStats st;
  const std::size_t n = b.x.size();
  prepareClothWorkspace(b, ws);
  for (std::size_t i = 0; i < n; ++i)
    if (b.pinned[i]) b.v[i] = Vec3d::Zero();
  const std::size_t g = p.grain;
  ws.rhs.resize(n);
  ws.r.resize(n);
  ws.z.resize(n);
  ws.p.resize(n);
  ws.Ap.resize(n);
  ws.precond.resize(n);
  using Clock = std::chrono::steady_clock;
  const auto seconds = [](Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); };
  const Clock::time_point t0 = Clock::now();
  computeForces(b, p, ws, true);
  assembleSystem(b, p, dt, ws);
  const bool multilevel = factorCoarse(p, ws);
  const Clock::time_point t1 = Clock::now();
  st.assemblySeconds = seconds(t0, t1);
  // Warm start from the previous step's dv: it changes little between steps (gravity and slowly
  // varying elastic forces), which saves a good part of the CG iterations.
  if (ws.dv.size() != n) ws.dv.assign(n, Vec3d::Zero());
  for (std::size_t i = 0; i < n; ++i)
    if (b.pinned[i]) ws.dv[i] = Vec3d::Zero();
  // Preconditioned CG (the system is symmetric positive definite: mass plus PSD stiffness) with the
  // multilevel preconditioner z = zJ + P1 t + P2 y (zJ = D^-1 r, t = D1^-1 P1^T r, y the coarse solve).
  // r . z needs no pass over z: r . P1 t = (P1^T r) . t and r . P2 y = (P2^T r) . y, sums over the
  // aggregates. So an iteration streams the vertices three times: the matvec with p . Ap; the updates of
  // dv, r and zJ with r . r and r . zJ; and the new direction p = zJ + P1 t + P2 y + beta p. Every sum is
  // over fixed blocks or in a fixed order (bit-identical at any thread count).
  struct Dots {
    double rz = 0, rr = 0;
  };
  const auto updateDots = [&](double a) {
    struct Pair {
      double rr = 0, rz = 0;
    };
    const Pair s = deterministicReduce<Pair>(n, g, Pair{}, [&](std::size_t lo, std::size_t hi) {
      Pair q;
      for (std::size_t i = lo; i < hi; ++i) {
        if (a != 0) {
          ws.dv[i] += a * ws.p[i];
          ws.r[i] -= a * ws.Ap[i];
        }
        ws.z[i] = ws.precond[i].cast<double>() * ws.r[i];
        q.rr += ws.r[i].squaredNorm();
        q.rz += ws.r[i].dot(ws.z[i]);
      }
      return q;
    }, [](Pair l, const Pair& r) { l.rr += r.rr; l.rz += r.rz; return l; });
    Dots d;
    d.rr = s.rr;
    d.rz = s.rz;
    if (multilevel) {
      parallelBlocks(ws.midSum.size(), g, [&](std::size_t lo, std::size_t hi) {
        for (std::size_t c = lo; c < hi; ++c) {
          Vec3d sum = Vec3d::Zero();
          for (int m = ws.midStart[c]; m < ws.midStart[c + 1]; ++m) sum += ws.r[std::size_t(ws.midMember[std::size_t(m)])];
          ws.midSum[c] = sum;
        }
      });
      // The coarse aggregates are unions of the middle ones: restrict from their sums, in a fixed order.
      std::fill(ws.coarseRhs.begin(), ws.coarseRhs.end(), 0.0);
      for (std::size_t c = 0; c < ws.midSum.size(); ++c) {
        Eigen::Map<Vec3d>(&ws.coarseRhs[3 * std::size_t(ws.midUp[c])]) += ws.midSum[c];
        const Vec3d t = ws.midInverse[c] * ws.midSum[c];
        d.rz += ws.midSum[c].dot(t);
        ws.midSum[c] = t;
      }
      ws.coarse->solve(ws.coarseRhs.data(), ws.coarseSol.data());
      for (std::size_t k = 0; k < ws.coarseRhs.size(); ++k) d.rz += ws.coarseRhs[k] * ws.coarseSol[k];
    }
    return d;
  };
  // p = z + beta p (first: p = z), and its single-precision copy for the product.
  const auto newDirection = [&](double beta, bool first) {
    parallelBlocks(n, g, [&](std::size_t lo, std::size_t hi) {
      for (std::size_t i = lo; i < hi; ++i) {
        Vec3d z = ws.z[i];
        if (multilevel && ws.aggOf[i] >= 0)
          z += Eigen::Map<const Vec3d>(&ws.coarseSol[3 * std::size_t(ws.aggOf[i])]) + ws.midSum[std::size_t(ws.midOf[i])];
        ws.p[i] = first ? z : Vec3d(z + beta * ws.p[i]);
        ws.pf[i] << ws.p[i].cast<float>(), 0.0f;
      }
    });
  };
  ws.pf.resize(n);
  parallelBlocks(n, g, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t i = lo; i < hi; ++i) ws.pf[i] << ws.dv[i].cast<float>(), 0.0f;
  });
  applySystemDot(ws, g, ws.dv, ws.pf, ws.Ap);
  const double bnorm = std::sqrt(deterministicSum(n, g, [&](std::size_t lo, std::size_t hi) {
    double s = 0;
    for (std::size_t i = lo; i < hi; ++i) {
      ws.r[i] = ws.rhs[i] - ws.Ap[i];
      s += ws.rhs[i].squaredNorm();
    }
    return s;
  }));
  Dots d = updateDots(0.0);
  double rnorm = std::sqrt(d.rr);
  if (!(bnorm > 0)) {
    std::fill(ws.dv.begin(), ws.dv.end(), Vec3d::Zero());
    rnorm = 0;
  } else if (rnorm > p.cgTolerance * bnorm) {
    newDirection(0.0, true);
    int it = 0;
    while (it < p.cgMaxIterations && rnorm > p.cgTolerance * bnorm) {
      const double pAp = applySystemDot(ws, g, ws.p, ws.pf, ws.Ap);
      if (!(pAp > 0)) break;
      const double a = d.rz / pAp;
      const Dots d1 = updateDots(a);
      rnorm = std::sqrt(d1.rr);
      const double beta_cg = d1.rz / d.rz;
      d = d1;
      ++it;
      if (rnorm > p.cgTolerance * bnorm && it < p.cgMaxIterations) newDirection(beta_cg, false);
    }
    st.cgIterations = it;
  }
  st.cgResidual = bnorm > 0 ? rnorm / bnorm : 0.0;
  ws.invMass.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    if (b.pinned[i]) { b.v[i] = Vec3d::Zero(); ws.invMass[i] = 0; continue; }
    b.v[i] += ws.dv[i];
    ws.invMass[i] = b.mass[i] > 0 ? 1.0 / b.mass[i] : 0.0;
  }
  const Clock::time_point t2 = Clock::now();
  st.solveSeconds = seconds(t1, t2);
  st.collision = resolveClothCollisions(b.x, b.v, ws.invMass, b.tris, b.edges, obstacles, dt, p.collision, ws.collision);
  st.collisionSeconds = seconds(t2, Clock::now());
  parallelBlocks(n, g, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t i = lo; i < hi; ++i) b.x[i] += dt * b.v[i];
  });
  return st;
}

}  // namespace mb
