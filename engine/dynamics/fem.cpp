#include "engine/dynamics/fem.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include <Eigen/LU>
#include <Eigen/SVD>

#include "engine/core/parallel.h"
#include "engine/mesh/marching_tets.h"

namespace mb {

using Mat34 = Eigen::Matrix<double, 3, 4>;
using Eigen::Matrix3d;
using Eigen::Quaterniond;

double lameMu(double E, double nu) { return E / (2.0 * (1.0 + nu)); }
double lameLambda(double E, double nu) { return E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)); }

Matrix3d corotatedStress(const Matrix3d& F, const Matrix3d& R, double mu, double lambda) {
  const double tr = (R.transpose() * F).trace() - 3.0;
  return 2.0 * mu * (F - R) + lambda * tr * R;
}

double corotatedEnergyDensity(const Matrix3d& F, const Matrix3d& R, double mu, double lambda) {
  const double tr = (R.transpose() * F).trace() - 3.0;
  return mu * (F - R).squaredNorm() + 0.5 * lambda * tr * tr;
}

void extractRotation(const Matrix3d& F, Quaterniond& q, int iterations) {
  if (!(F.determinant() > 0.0)) {
    // Inverted or flat: the ascent can stall in a local maximum of tr(R^T F) (a rotation that sees the
    // flipped element as merely turned, with no force to undo the flip). Irving et al. 2004 sec. 5:
    // F = U S V^T with the sign of the smallest singular value moved into U so that det U = det V = 1;
    // R = U V^T is then the global maximiser and the energy pushes s_3 back through zero.
    Eigen::JacobiSVD<Matrix3d> svd(F, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Matrix3d U = svd.matrixU();
    const Matrix3d V = svd.matrixV();
    if (U.determinant() * V.determinant() < 0.0) U.col(2) *= -1.0;
    q = Quaterniond(U * V.transpose());
    q.normalize();
    return;
  }
  // Mueller, Bender, Chentanez, Macklin 2016: rotate R about omega = sum_i r_i x f_i / |sum_i r_i . f_i|,
  // a damped fixed-point ascent of tr(R^T F). Its maximiser over proper rotations is U V^T with the
  // sign of the smallest singular value flipped when det F < 0: the rotation of Irving et al. 2004.
  for (int it = 0; it < iterations; ++it) {
    const Matrix3d R = q.toRotationMatrix();
    const Vec3d omega = (R.col(0).cross(F.col(0)) + R.col(1).cross(F.col(1)) + R.col(2).cross(F.col(2))) /
                        (std::abs(R.col(0).dot(F.col(0)) + R.col(1).dot(F.col(1)) + R.col(2).dot(F.col(2))) + 1e-9);
    const double w = omega.norm();
    if (w < 1e-12) break;
    const bool last = w < 1e-9;  // converged to rounding of the force: apply and stop
    q = Quaterniond(Eigen::AngleAxisd(w, omega / w)) * q;
    q.normalize();
    if (last) break;
  }
}

namespace {

void buildTopology(FemBody& b) {
  const std::size_t n = b.x.size(), nt = b.tets.size();
  // Node -> corner incidence (counting sort keeps ascending tet order).
  b.nodeCornerStart.assign(n + 1, 0);
  for (const auto& t : b.tets)
    for (int a = 0; a < 4; ++a) ++b.nodeCornerStart[std::size_t(t[a]) + 1];
  for (std::size_t i = 0; i < n; ++i) b.nodeCornerStart[i + 1] += b.nodeCornerStart[i];
  b.nodeCorner.assign(std::size_t(b.nodeCornerStart[n]), 0);
  {
    std::vector<int> fill(b.nodeCornerStart.begin(), b.nodeCornerStart.end() - 1);
    for (std::size_t t = 0; t < nt; ++t)
      for (int a = 0; a < 4; ++a) b.nodeCorner[std::size_t(fill[std::size_t(b.tets[t][a])]++)] = int(t * 4 + a);
  }
  // Block pattern: row i holds i and every node sharing an element with it.
  b.blockStart.assign(n + 1, 0);
  b.blockCol.clear();
  std::vector<int> cols;
  for (std::size_t i = 0; i < n; ++i) {
    cols.clear();
    cols.push_back(int(i));
    for (int c = b.nodeCornerStart[i]; c < b.nodeCornerStart[i + 1]; ++c) {
      const auto& t = b.tets[std::size_t(b.nodeCorner[std::size_t(c)] / 4)];
      for (int a = 0; a < 4; ++a) cols.push_back(t[a]);
    }
    std::sort(cols.begin(), cols.end());
    cols.erase(std::unique(cols.begin(), cols.end()), cols.end());
    b.blockCol.insert(b.blockCol.end(), cols.begin(), cols.end());
    b.blockStart[i + 1] = int(b.blockCol.size());
  }
  b.diagBlock.assign(n, 0);
  auto findBlock = [&](int i, int j) {
    const auto first = b.blockCol.begin() + b.blockStart[std::size_t(i)];
    const auto last = b.blockCol.begin() + b.blockStart[std::size_t(i) + 1];
    return int(std::lower_bound(first, last, j) - b.blockCol.begin());
  };
  for (std::size_t i = 0; i < n; ++i) b.diagBlock[i] = findBlock(int(i), int(i));
  b.transposeBlock.assign(b.blockCol.size(), 0);
  for (std::size_t i = 0; i < n; ++i)
    for (int k = b.blockStart[i]; k < b.blockStart[i + 1]; ++k)
      b.transposeBlock[std::size_t(k)] = findBlock(b.blockCol[std::size_t(k)], int(i));
  // Block contributions, ascending tet order per block.
  const std::size_t nb = b.blockCol.size();
  std::vector<int> slot(nt * 16);
  b.blockContribStart.assign(nb + 1, 0);
  for (std::size_t t = 0; t < nt; ++t)
    for (int a = 0; a < 4; ++a)
      for (int c = 0; c < 4; ++c) {
        const int s = findBlock(b.tets[t][a], b.tets[t][c]);
        slot[t * 16 + std::size_t(a * 4 + c)] = s;
        ++b.blockContribStart[std::size_t(s) + 1];
      }
  for (std::size_t s = 0; s < nb; ++s) b.blockContribStart[s + 1] += b.blockContribStart[s];
  b.blockContrib.assign(std::size_t(b.blockContribStart[nb]), 0);
  std::vector<int> fill(b.blockContribStart.begin(), b.blockContribStart.end() - 1);
  for (std::size_t e = 0; e < nt * 16; ++e) b.blockContrib[std::size_t(fill[std::size_t(slot[e])]++)] = int(e);
}

Matrix3d deformationGradient(const FemBody& b, std::size_t t, const std::vector<Vec3d>& x) {
  const auto& e = b.tets[t];
  Matrix3d Ds;
  Ds.col(0) = x[std::size_t(e[1])] - x[std::size_t(e[0])];
  Ds.col(1) = x[std::size_t(e[2])] - x[std::size_t(e[0])];
  Ds.col(2) = x[std::size_t(e[3])] - x[std::size_t(e[0])];
  return Ds * b.DmInv[t];
}

double dotNodes(const std::vector<Vec3d>& a, const std::vector<Vec3d>& b) {
  return deterministicSum(a.size(), 2048, [&](std::size_t lo, std::size_t hi) {
    double s0 = 0.0, s1 = 0.0, s2 = 0.0;
    for (std::size_t i = lo; i < hi; ++i) {
      s0 += a[i].x() * b[i].x();
      s1 += a[i].y() * b[i].y();
      s2 += a[i].z() * b[i].z();
    }
    return s0 + s1 + s2;
  });
}

double maxAbsNodes(const std::vector<Vec3d>& a) {
  double m = 0.0;
  for (const Vec3d& v : a) m = std::max(m, v.cwiseAbs().maxCoeff());
  return m;
}

// y = A x for the block matrix (row-parallel, each row summed in column order).
void blockMultiply(const FemBody& b, const std::vector<Matrix3d>& A, const std::vector<Vec3d>& x,
                   std::vector<Vec3d>& y, std::size_t grain) {
  y.resize(x.size());
  parallelBlocks(x.size(), grain, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t i = lo; i < hi; ++i) {
      Vec3d s = Vec3d::Zero();
      for (int k = b.blockStart[i]; k < b.blockStart[i + 1]; ++k)
        s.noalias() += A[std::size_t(k)] * x[std::size_t(b.blockCol[std::size_t(k)])];
      y[i] = s;
    }
  });
}

// Warped stiffness K_ab = V (2 mu (b_a . b_c) I + lambda g_a g_c^T), g = R b, summed per block.
void assembleStiffness(const FemBody& b, FemWorkspace& ws, std::size_t grain) {
  const std::size_t nb = b.blockCol.size();
  ws.blocks.resize(nb);
  // K is symmetric (K_ji = K_ij^T): blocks on and above the diagonal are summed, the others copied after.
  parallelBlocks(nb, grain, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t s = lo; s < hi; ++s) {
      if (std::size_t(b.transposeBlock[s]) < s) continue;
      Matrix3d K = Matrix3d::Zero();
      for (int k = b.blockContribStart[s]; k < b.blockContribStart[s + 1]; ++k) {
        const int e = b.blockContrib[std::size_t(k)];
        const std::size_t t = std::size_t(e / 16);
        const int a = (e % 16) / 4, c = e % 4;
        const double V = b.restVolume[t];
        const double bb = b.restGradient[t].col(a).dot(b.restGradient[t].col(c));
        K.diagonal().array() += 2.0 * b.mu * V * bb;
        K.noalias() += (b.lambda * V) * ws.tetG[t].col(a) * ws.tetG[t].col(c).transpose();
      }
      ws.blocks[s] = K;
    }
  });
  parallelBlocks(nb, grain, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t s = lo; s < hi; ++s)
      if (std::size_t(b.transposeBlock[s]) < s) ws.blocks[s] = ws.blocks[std::size_t(b.transposeBlock[s])].transpose();
  });
}

int solveCg(const FemBody& b, FemWorkspace& ws, const FemParams& p, std::vector<Vec3d>& x,
            const std::vector<Vec3d>& rhs, bool& failed) {
  const std::size_t n = rhs.size();
  ws.precond.resize(n);
  for (std::size_t i = 0; i < n; ++i) ws.precond[i] = ws.blocks[std::size_t(b.diagBlock[i])].inverse();
  x.assign(n, Vec3d::Zero());
  ws.r = rhs;
  ws.z.resize(n);
  ws.p.resize(n);
  auto precondition = [&] {
    parallelBlocks(n, p.grain, [&](std::size_t lo, std::size_t hi) {
      for (std::size_t i = lo; i < hi; ++i) ws.z[i] = ws.precond[i] * ws.r[i];
    });
  };
  const double bnorm = std::sqrt(dotNodes(rhs, rhs));
  if (bnorm == 0.0) return 0;
  precondition();
  ws.p = ws.z;
  double rz = dotNodes(ws.r, ws.z);
  int it = 0;
  for (; it < p.cgMaxIterations; ++it) {
    if (std::sqrt(dotNodes(ws.r, ws.r)) <= p.cgTolerance * bnorm) break;
    blockMultiply(b, ws.blocks, ws.p, ws.q, p.grain);
    const double alpha = rz / dotNodes(ws.p, ws.q);
    parallelBlocks(n, p.grain, [&](std::size_t lo, std::size_t hi) {
      for (std::size_t i = lo; i < hi; ++i) {
        x[i] += alpha * ws.p[i];
        ws.r[i] -= alpha * ws.q[i];
      }
    });
    precondition();
    const double rzNew = dotNodes(ws.r, ws.z);
    const double beta = rzNew / rz;
    rz = rzNew;
    parallelBlocks(n, p.grain, [&](std::size_t lo, std::size_t hi) {
      for (std::size_t i = lo; i < hi; ++i) ws.p[i] = ws.z[i] + beta * ws.p[i];
    });
  }
  if (it == p.cgMaxIterations && std::sqrt(dotNodes(ws.r, ws.r)) > p.cgTolerance * bnorm) failed = true;
  return it;
}

bool solveCholmod(const FemBody& b, FemWorkspace& ws, std::vector<Vec3d>& x, const std::vector<Vec3d>& rhs) {
  const std::size_t n = rhs.size();
  ws.triplets.clear();
  for (std::size_t i = 0; i < n; ++i)
    for (int k = b.blockStart[i]; k < b.blockStart[i + 1]; ++k) {
      const int j = b.blockCol[std::size_t(k)];
      if (std::size_t(j) > i) break;  // columns sorted: the rest is the upper triangle
      const Matrix3d& B = ws.blocks[std::size_t(k)];
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
          const int row = int(3 * i) + r, col = 3 * j + c;
          if (row >= col) ws.triplets.push_back({row, col, B(r, c)});
        }
    }
  if (!ws.cholmod.factor(int(3 * n), ws.triplets)) return false;
  x.resize(n);
  ws.cholmod.solve(rhs.front().data(), x.front().data());
  return true;
}

}  // namespace

FemBody makeFemBody(const std::vector<Vec3d>& rest, const std::vector<std::array<int, 4>>& tets,
                    const FemMaterial& m, const std::vector<double>* massVolume) {
  FemBody b;
  b.restX = rest;
  b.x = rest;
  b.v.assign(rest.size(), Vec3d::Zero());
  b.fixed.assign(rest.size(), 0);
  b.tets = tets;
  b.mu = lameMu(m.youngsModulus, m.poissonRatio);
  b.lambda = lameLambda(m.youngsModulus, m.poissonRatio);
  b.massDamping = m.massDamping;
  b.stiffnessDamping = m.stiffnessDamping;
  b.friction = m.friction;
  const std::size_t nt = tets.size();
  b.DmInv.resize(nt);
  b.restVolume.resize(nt);
  b.restGradient.resize(nt);
  b.rotation.assign(nt, Quaterniond::Identity());
  std::vector<double> mass(rest.size(), 0.0);
  for (std::size_t t = 0; t < nt; ++t) {
    for (int a = 0; a < 4; ++a)
      if (tets[t][a] < 0 || std::size_t(tets[t][a]) >= rest.size())
        throw std::invalid_argument("makeFemBody: node index out of range in element " + std::to_string(t));
    Matrix3d Dm;
    for (int c = 0; c < 3; ++c) Dm.col(c) = rest[std::size_t(tets[t][c + 1])] - rest[std::size_t(tets[t][0])];
    const double det = Dm.determinant();
    if (!(det > 0.0))
      throw std::invalid_argument("makeFemBody: degenerate or inverted rest element " + std::to_string(t));
    b.DmInv[t] = Dm.inverse();
    b.restVolume[t] = det / 6.0;
    // dF = sum_a dx_a b_a^T with b_a the rows of Dm^-1 for a = 1..3 and b_0 = -(b_1 + b_2 + b_3).
    for (int a = 0; a < 3; ++a) b.restGradient[t].col(a + 1) = b.DmInv[t].row(a).transpose();
    b.restGradient[t].col(0) = -(b.restGradient[t].col(1) + b.restGradient[t].col(2) + b.restGradient[t].col(3));
    const double mv = massVolume ? (*massVolume)[t] : b.restVolume[t];
    for (int a = 0; a < 4; ++a) mass[std::size_t(tets[t][a])] += 0.25 * m.density * mv;
  }
  double mean = 0.0;
  for (double v : mass) mean += v;
  mean = rest.empty() ? 0.0 : mean / double(rest.size());
  const double floor = m.massFloorFraction * mean;
  b.mass.resize(rest.size());
  for (std::size_t i = 0; i < rest.size(); ++i) b.mass[i] = std::max(mass[i], floor);
  buildTopology(b);
  b.tetBlock.assign(16 * nt, -1);
  for (std::size_t k = 0; k + 1 < b.blockContribStart.size(); ++k)
    for (int e = b.blockContribStart[k]; e < b.blockContribStart[k + 1]; ++e) b.tetBlock[std::size_t(b.blockContrib[std::size_t(e)])] = int(k);
  return b;
}

FemBody makeFemBody(const TetMesh& mesh, const FemMaterial& m) {
  std::vector<Vec3d> rest(mesh.nodeMaterial.size());
  for (std::size_t i = 0; i < rest.size(); ++i) rest[i] = mesh.nodeMaterial[i].cast<double>();
  if (!m.embeddedMass || mesh.nodePhi.size() != rest.size()) return makeFemBody(rest, mesh.tets, m);
  std::vector<double> inside(mesh.tetCount());
  for (std::size_t t = 0; t < inside.size(); ++t) {
    std::array<Vec3d, 4> x;
    std::array<double, 4> phi;
    for (int a = 0; a < 4; ++a) {
      x[a] = rest[std::size_t(mesh.tets[t][a])];
      phi[a] = mesh.nodePhi[std::size_t(mesh.tets[t][a])];
    }
    inside[t] = tetInsideVolume(x, phi);
  }
  return makeFemBody(rest, mesh.tets, m, &inside);
}

double computeElasticForces(FemBody& b, std::vector<Vec3d>& force, FemWorkspace& ws, int rotationIterations,
                            std::size_t grain) {
  const std::size_t nt = b.tets.size(), n = b.x.size();
  ws.tetForce.resize(nt);
  ws.tetG.resize(nt);
  const double energy = deterministicSum(nt, grain == 0 ? nt + 1 : grain, [&](std::size_t lo, std::size_t hi) {
    double e = 0.0;
    for (std::size_t t = lo; t < hi; ++t) {
      const Matrix3d F = deformationGradient(b, t, b.x);
      extractRotation(F, b.rotation[t], rotationIterations);
      const Matrix3d R = b.rotation[t].toRotationMatrix();
      const Matrix3d P = corotatedStress(F, R, b.mu, b.lambda);
      // f_a = -V P b_a (the gradient of V Psi(F) with dF/dx_a = . b_a^T).
      ws.tetForce[t].noalias() = (-b.restVolume[t]) * P * b.restGradient[t];
      ws.tetG[t].noalias() = R * b.restGradient[t];
      e += b.restVolume[t] * corotatedEnergyDensity(F, R, b.mu, b.lambda);
    }
    return e;
  });
  force.resize(n);
  parallelBlocks(n, grain, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t i = lo; i < hi; ++i) {
      Vec3d f = Vec3d::Zero();
      for (int c = b.nodeCornerStart[i]; c < b.nodeCornerStart[i + 1]; ++c) {
        const int e = b.nodeCorner[std::size_t(c)];
        f += ws.tetForce[std::size_t(e / 4)].col(e % 4);
      }
      force[i] = f;
    }
  });
  return energy;
}

FemStepStats stepFem(FemBody& b, const FemParams& p, const std::vector<KinematicObject>& objects, double dt,
                     FemWorkspace& ws) {
  FemStepStats stats;
  const std::size_t n = b.x.size();
  if (n == 0) return stats;
  ws.x0 = b.x;
  ws.v0 = b.v;
  ws.rhs.resize(n);
  const double alpha = b.massDamping, beta = b.stiffnessDamping;
  const double t1 = p.time + dt;
  // Contact points: the nodes, or the points embedded in the elements (see stepFem's header comment).
  const bool embedded = !b.contactTet.empty();
  const std::size_t nc = embedded ? b.contactTet.size() : n;
  auto pointOf = [&](std::size_t c, const std::vector<Vec3d>& X) -> Vec3d {
    if (!embedded) return X[c];
    const auto& t = b.tets[std::size_t(b.contactTet[c])];
    const auto& w = b.contactBary[c];
    return w[0] * X[std::size_t(t[0])] + w[1] * X[std::size_t(t[1])] + w[2] * X[std::size_t(t[2])] + w[3] * X[std::size_t(t[3])];
  };
  auto pointFixed = [&](std::size_t c) {
    if (!embedded) return b.fixed[c] != 0;
    const auto& t = b.tets[std::size_t(b.contactTet[c])];
    return b.fixed[std::size_t(t[0])] && b.fixed[std::size_t(t[1])] && b.fixed[std::size_t(t[2])] && b.fixed[std::size_t(t[3])];
  };
  ws.contactTarget.assign(nc, std::numeric_limits<double>::infinity());
  ws.contactNormal.resize(nc);
  ws.contactStiffness.assign(nc, 0.0);
  ws.contactVelocity.assign(nc, Vec3d::Zero());
  ws.contactFriction.assign(nc, 0.0);
  ws.contactStick.assign(nc, 0);
  auto pointNodes = [&](std::size_t c, std::array<int, 4>& nodes, std::array<double, 4>& w) {
    if (!embedded) {
      nodes[0] = int(c);
      w[0] = 1.0;
      return 1;
    }
    const auto& tet = b.tets[std::size_t(b.contactTet[c])];
    for (int a = 0; a < 4; ++a) { nodes[a] = tet[a]; w[a] = b.contactBary[c][a]; }
    return 4;
  };
  // The velocity a held point is driven to: the landing normal velocity, the object's tangential one.
  auto contactGoal = [](const FemWorkspace& w, std::size_t c) {
    const Vec3d& nn = w.contactNormal[c];
    const Vec3d& vo = w.contactVelocity[c];
    return Vec3d(vo - vo.dot(nn) * nn + w.contactTarget[c] * nn);
  };
  double firstResidual = 0.0;
  for (int it = 0; it < std::max(1, p.newtonIterations); ++it) {
    // x_k = x0 + dt v_k; the residual of M (v - v0) = dt (f(x) - D v + M g). The first iterate too
    // (v_0 = v0): forces at x0 alone would drop the h^2 K v0 term of Baraff and Witkin's linearised step
    // (1998, eq. 18), and a body would not resist the velocity it starts the step with.
    parallelBlocks(n, p.grain, [&](std::size_t lo, std::size_t hi) {
      for (std::size_t i = lo; i < hi; ++i) b.x[i] = ws.x0[i] + dt * b.v[i];
    });
    computeElasticForces(b, ws.force, ws, p.rotationIterations, p.grain);
    assembleStiffness(b, ws, p.grain);
    if (beta != 0.0) blockMultiply(b, ws.blocks, b.v, ws.tmp, p.grain);
    parallelBlocks(n, p.grain, [&](std::size_t lo, std::size_t hi) {
      for (std::size_t i = lo; i < hi; ++i) {
        if (b.fixed[i]) { ws.rhs[i].setZero(); continue; }
        const double m = b.mass[i];
        Vec3d damp = alpha * m * b.v[i];
        if (beta != 0.0) damp += beta * ws.tmp[i];
        ws.rhs[i] = dt * (ws.force[i] - damp + m * p.gravity) - m * (b.v[i] - ws.v0[i]);
      }
    });
    const double res = maxAbsNodes(ws.rhs);
    if (it == 0) firstResidual = std::max(res, 1e-300);
    stats.residual = res / firstResidual;
    if (it > 0 && stats.residual < p.newtonTolerance) break;
    // A = (1 + dt alpha) M + (dt beta + dt^2) K; fixed nodes keep their velocity (identity-like rows).
    const double kScale = dt * beta + dt * dt;
    parallelBlocks(n, p.grain, [&](std::size_t lo, std::size_t hi) {
      for (std::size_t i = lo; i < hi; ++i)
        for (int k = b.blockStart[i]; k < b.blockStart[i + 1]; ++k) {
          const std::size_t j = std::size_t(b.blockCol[std::size_t(k)]);
          Matrix3d& B = ws.blocks[std::size_t(k)];
          if (b.fixed[i] || b.fixed[j]) B.setZero(); else B *= kScale;
          if (j == i) B.diagonal().array() += (b.fixed[i] ? 1.0 : 1.0 + dt * alpha) * b.mass[i];
        }
    });
    // Active contacts for this iterate: points whose position x0 + dt v_k lies inside an object, plus
    // those active before whose penalty still pushes. The landing velocity makes phi(x1) = 0:
    // (v1 - v_obj) . n = -phi(x0) / dt. A new contact starts sticking (static friction).
    if (!objects.empty() && p.contactPenalty > 0.0)
      parallelBlocks(nc, p.grain, [&](std::size_t lo, std::size_t hi) {
        for (std::size_t c = lo; c < hi; ++c) {
          if (pointFixed(c)) continue;
          const bool wasActive = std::isfinite(ws.contactTarget[c]);
          const Vec3d x0 = pointOf(c, ws.x0);
          const KinematicContact k = closestKinematic(objects, x0 + dt * pointOf(c, b.v), t1);
          if (k.phi >= 0.0 && !wasActive) continue;
          const double phi0 = closestKinematic(objects, x0, t1, 1e-4, -1e30).phi;
          ws.contactNormal[c] = k.normal;
          ws.contactTarget[c] = k.velocity.dot(k.normal) - phi0 / dt;
          ws.contactVelocity[c] = k.velocity;
          ws.contactFriction[c] = std::max(b.friction, k.friction);
          if (!wasActive) ws.contactStick[c] = 1;
        }
      });
    if (!objects.empty() && p.contactPenalty > 0.0) {
      // The penalty k/2 |P (v_p - g)|^2 on a point's velocity v_p = sum_a w_a v_a towards its goal g
      // (normal part: the landing velocity; tangential part: the object's) adds k w_a w_c P to block
      // (a, c) and k w_a P (g - v_p) to row a. P = n n^T for a sliding point; P = I for a sticking one,
      // which static friction holds inside the implicit solve (an explicit friction filter after the
      // solve could only stop the contact point's own small share of the mass). k scales with the
      // mean diagonal of the point's nodes, read before any penalty is added.
      ws.nodeScale.resize(n);
      for (std::size_t i = 0; i < n; ++i) ws.nodeScale[i] = ws.blocks[std::size_t(b.diagBlock[i])].trace() / 3.0;
      for (std::size_t c = 0; c < nc; ++c) {
        if (!std::isfinite(ws.contactTarget[c])) continue;
        const Vec3d& nn = ws.contactNormal[c];
        const Matrix3d P = ws.contactStick[c] ? Matrix3d::Identity() : Matrix3d(nn * nn.transpose());
        const Vec3d goal = contactGoal(ws, c);
        std::array<int, 4> nodes{};
        std::array<double, 4> w{};
        const int count = pointNodes(c, nodes, w);
        double scale = 0.0;
        for (int a = 0; a < count; ++a) scale += w[a] * ws.nodeScale[std::size_t(nodes[a])];
        const double k = p.contactPenalty * scale;
        ws.contactStiffness[c] = k;
        const Vec3d gap = P * (goal - pointOf(c, b.v));
        for (int a = 0; a < count; ++a) {
          const std::size_t ia = std::size_t(nodes[a]);
          if (b.fixed[ia]) continue;
          ws.rhs[ia] += k * w[a] * gap;
          for (int d = 0; d < count; ++d) {
            const std::size_t id = std::size_t(nodes[d]);
            if (b.fixed[id]) continue;
            const int blk = embedded ? b.tetBlock[16 * std::size_t(b.contactTet[c]) + 4 * std::size_t(a) + std::size_t(d)] : b.diagBlock[ia];
            ws.blocks[std::size_t(blk)].noalias() += k * w[a] * w[d] * P;
          }
        }
      }
    }
    bool failed = false;
    if (p.solver == FemLinearSolver::Cholmod) {
      failed = !solveCholmod(b, ws, ws.dv, ws.rhs);
    } else {
      stats.cgIterations += solveCg(b, ws, p, ws.dv, ws.rhs, failed);
    }
    stats.solverFailed = stats.solverFailed || failed;
    if (p.solver == FemLinearSolver::Cholmod && failed) break;
    for (std::size_t i = 0; i < n; ++i) b.v[i] += ws.dv[i];
    ++stats.newtonIterations;
    // Active set: a contact whose penalty pulled the point towards the object (it would leave on its
    // own) is released for the next iteration: contact can only push. A sticking contact whose
    // tangential penalty force left the friction cone, |f_t| > mu f_n, slides from the next iteration.
    for (std::size_t c = 0; c < nc; ++c) {
      if (!std::isfinite(ws.contactTarget[c])) continue;
      const Vec3d& nn = ws.contactNormal[c];
      const Vec3d f = contactGoal(ws, c) - pointOf(c, b.v);  // force / k
      const double fn = f.dot(nn);
      if (fn < 0.0) { ws.contactTarget[c] = std::numeric_limits<double>::infinity(); continue; }
      if (ws.contactStick[c] && (f - fn * nn).norm() > ws.contactFriction[c] * fn) ws.contactStick[c] = 0;
    }
    // Without contact one Newton iteration is the linearised backward Euler of Baraff and Witkin 1998;
    // the further iterations are there to settle the contact active set.
    if (p.linearWithoutContact &&
        std::none_of(ws.contactTarget.begin(), ws.contactTarget.end(), [](double t) { return std::isfinite(t); }))
      break;
  }
  parallelBlocks(n, p.grain, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t i = lo; i < hi; ++i) b.x[i] = ws.x0[i] + dt * b.v[i];
  });
  // Contact (Bridson et al. 2002 sec. 7.2): project nodes found inside an object to its surface, remove
  // the approaching relative normal velocity and reduce the tangential one by mu |dv_n| (Coulomb).
  // Contact (Bridson et al. 2002 sec. 7.2), points in order (serial: the points of one element share
  // nodes): a point found inside an object is projected to its surface; its approaching relative normal
  // velocity is removed, and its tangential velocity reduced by mu times the normal impulse of the step
  // (Coulomb): the removed approach plus, for a point held by the penalty, the penalty's impulse
  // k (target - v . n). A correction d of a point is spread as dx_a = (w_a / m_a) d / S over its free
  // nodes, S = sum_c (w_c^2 / m_c), so the point itself moves by d; an impulse J changes its velocity by S J.
  int contacts = 0;
  if (!objects.empty()) {
    std::array<int, 4> nodes{};
    std::array<double, 4> w{};
    for (std::size_t c = 0; c < nc; ++c) {
      if (pointFixed(c)) continue;
      const bool held = std::isfinite(ws.contactTarget[c]);
      const KinematicContact k = closestKinematic(objects, pointOf(c, b.x), t1);
      if (k.phi >= 0.0 && !held) continue;
      ++contacts;
      const int count = pointNodes(c, nodes, w);
      double s = 0.0;
      for (int a = 0; a < count; ++a)
        if (!b.fixed[std::size_t(nodes[a])]) s += w[a] * w[a] / b.mass[std::size_t(nodes[a])];
      if (!(s > 0.0)) continue;
      auto spread = [&](std::vector<Vec3d>& X, const Vec3d& d) {
        for (int a = 0; a < count; ++a) {
          const std::size_t ia = std::size_t(nodes[a]);
          if (!b.fixed[ia]) X[ia] += (w[a] / b.mass[ia] / s) * d;
        }
      };
      const Vec3d n = k.phi < 0.0 || !held ? k.normal : ws.contactNormal[c];
      if (k.phi < 0.0) spread(b.x, -k.phi * k.normal);
      const Vec3d v = pointOf(c, b.v);
      const Vec3d rel = v - k.velocity;
      const double vn = rel.dot(n);
      double pushed = std::max(0.0, -vn);
      if (held) pushed += s * ws.contactStiffness[c] * std::max(0.0, ws.contactTarget[c] - v.dot(ws.contactNormal[c]));
      Vec3d vt = rel - vn * n;
      const double vtn = vt.norm();
      const double mu = std::max(b.friction, k.friction);
      if (vtn > 0.0) vt *= std::max(0.0, 1.0 - mu * pushed / vtn);
      spread(b.v, vt + std::max(vn, 0.0) * n - rel);
    }
  }
  stats.contacts = contacts;
  return stats;
}

double femKineticEnergy(const FemBody& b) {
  double e = 0.0;
  for (std::size_t i = 0; i < b.x.size(); ++i) e += 0.5 * b.mass[i] * b.v[i].squaredNorm();
  return e;
}

double femElasticEnergy(const FemBody& b, int rotationIterations) {
  double e = 0.0;
  for (std::size_t t = 0; t < b.tets.size(); ++t) {
    const Matrix3d F = deformationGradient(b, t, b.x);
    Quaterniond q = b.rotation[t];
    extractRotation(F, q, rotationIterations);
    e += b.restVolume[t] * corotatedEnergyDensity(F, q.toRotationMatrix(), b.mu, b.lambda);
  }
  return e;
}

double femGravityEnergy(const FemBody& b, const Vec3d& g) {
  double e = 0.0;
  for (std::size_t i = 0; i < b.x.size(); ++i) e -= b.mass[i] * g.dot(b.x[i]);
  return e;
}

}  // namespace mb
