#include "engine/fluid/coupling.h"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "engine/core/parallel.h"
#include "engine/grid/interpolate.h"

namespace mb {

namespace {

constexpr std::uint8_t kFluid = std::uint8_t(CellKind::Fluid);
constexpr std::uint8_t kSolid = std::uint8_t(CellKind::Solid);
constexpr std::uint8_t kAir = std::uint8_t(CellKind::Air);

}  // namespace

MgpcgStats solveCouplingPressure(const CouplingSolveInput& in, const MgpcgOptions& options, CouplingWorkspace& ws,
                                 Array3f& pressure) {
  const GridShape& g = *in.grid;
  const Array3u8& kind = *in.kind;
  const int nx = g.nx, ny = g.ny, nz = g.nz;
  const Array3f &u = *in.u, &v = *in.v, &w = *in.w;
  const DomainBoundary& bc = in.boundary;
  if (ws.rhs.size() != g.cellCount()) ws.rhs.resize(nx, ny, nz);
  const double scale = -in.density * g.dx / in.dt;
  const Array3f* S = in.divergenceSource && in.divergenceSource->size() == g.cellCount() ? in.divergenceSource : nullptr;
  // A wall face carries the wall's velocity (0), whatever the array holds there.
  const bool wx0 = bc[int(Side::XMin)] == BoundaryKind::Wall, wx1 = bc[int(Side::XMax)] == BoundaryKind::Wall;
  const bool wy0 = bc[int(Side::YMin)] == BoundaryKind::Wall, wy1 = bc[int(Side::YMax)] == BoundaryKind::Wall;
  const bool wz0 = bc[int(Side::ZMin)] == BoundaryKind::Wall, wz1 = bc[int(Side::ZMax)] == BoundaryKind::Wall;
  parallelBlocks(std::size_t(ny) * nz, poissonRowGrain(nx), [&](std::size_t r0, std::size_t r1) {
    for (std::size_t r = r0; r < r1; ++r) {
      const int j = int(r % std::size_t(ny)), k = int(r / std::size_t(ny));
      for (int i = 0; i < nx; ++i) {
        const std::size_t c = std::size_t(i) + std::size_t(nx) * r;
        if (kind.data[c] != kFluid) { ws.rhs.data[c] = 0.0; continue; }
        const double ul = (i == 0 && wx0) ? 0.0 : u(i, j, k), uh = (i == nx - 1 && wx1) ? 0.0 : u(i + 1, j, k);
        const double vl = (j == 0 && wy0) ? 0.0 : v(i, j, k), vh = (j == ny - 1 && wy1) ? 0.0 : v(i, j + 1, k);
        const double wl = (k == 0 && wz0) ? 0.0 : w(i, j, k), wh = (k == nz - 1 && wz1) ? 0.0 : w(i, j, k + 1);
        const double out = (uh - ul) + (vh - vl) + (wh - wl) - (S ? double(S->data[c]) * g.dx : 0.0);
        ws.rhs.data[c] = scale * out;
      }
    }
  });
  MgpcgOptions o = options;
  if (in.sheetNodes) o.closedFaceTransfers = false;
  ws.solver.setup(kind, bc, o, in.liquidPhi, kGhostFluidThetaMin, in.weights);
  if (in.rigid && !in.rigid->empty()) ws.solver.setLowRank(*in.rigid);
  const MgpcgStats st = ws.solver.solve(ws.rhs, ws.x);
  if (!st.finite) throw std::runtime_error("coupling pressure: the solve produced a non-finite residual");
  if (pressure.size() != g.cellCount()) pressure.resize(nx, ny, nz);
  parallelBlocks(g.cellCount(), std::size_t(1) << 15, [&](std::size_t b, std::size_t e) {
    for (std::size_t c = b; c < e; ++c) pressure.data[c] = kind.data[c] == kFluid ? float(ws.x.data[c]) : 0.0f;
  });
  return st;
}

void addRigidCouplingBodies(const GridShape& g, const DomainBoundary& boundary, double rhoRef,
                            const std::vector<RigidCouplingBody>& bodies, Array3u8& kind, FaceWeights& weights,
                            Array3f& u, Array3f& v, Array3f& w, std::vector<LowRankTerm>& terms) {
  terms.assign(bodies.size(), LowRankTerm{});
  if (bodies.empty()) return;
  const int n[3] = {g.nx, g.ny, g.nz};
  Array3f* vel[3] = {&u, &v, &w};
  Array3f* wt[3] = {&weights.x, &weights.y, &weights.z};
  for (int a = 0; a < 3; ++a) {
    const int fd[3] = {n[0] + (a == 0), n[1] + (a == 1), n[2] + (a == 2)};
    if (vel[a]->nx != fd[0] || vel[a]->ny != fd[1] || vel[a]->nz != fd[2] || wt[a]->size() != vel[a]->size())
      throw std::invalid_argument("addRigidCouplingBodies: face arrays of the wrong shape");
  }
  auto cellIndex = [&](int i, int j, int k) { return std::size_t(i) + std::size_t(g.nx) * (std::size_t(j) + std::size_t(g.ny) * std::size_t(k)); };
  // The faces each body reaches, with their fractions; a face two bodies reach goes to the larger s.
  struct Hit {
    std::uint8_t axis;
    std::uint32_t face;
    std::uint32_t body;
    float s;
  };
  std::vector<Hit> hits;
  struct Candidate {
    std::uint8_t axis;
    int i, j, k;
    double phi;
  };
  std::vector<Candidate> candidates;
  for (std::size_t b = 0; b < bodies.size(); ++b) {
    const RigidCouplingBody& B = bodies[b];
    if (!B.distance || !(B.mass > 0)) throw std::invalid_argument("addRigidCouplingBodies: a body without a distance or a positive mass");
    // The body's distance at every face within a cell of its bounds (interior faces: the domain sides are
    // walls or open), once.
    candidates.clear();
    double yShare = 0.0;  // dx^3 sum of s over the y faces: the volume the faces share with the body
    for (int a = 0; a < 3; ++a) {
      int lo[3], hi[3];
      for (int d = 0; d < 3; ++d) {
        // Face centres along d sit at integer (d == a) or half-integer offsets; a face within dx of the body.
        const double off = d == a ? 0.0 : 0.5;
        lo[d] = std::max(d == a ? 1 : 0, int(std::floor((B.lo[d] - g.origin[d]) / g.dx - off)) - 1);
        hi[d] = std::min(n[d] - 1, int(std::ceil((B.hi[d] - g.origin[d]) / g.dx - off)) + 1);
      }
      for (int k = lo[2]; k <= hi[2]; ++k)
        for (int j = lo[1]; j <= hi[1]; ++j)
          for (int i = lo[0]; i <= hi[0]; ++i) {
            Vec3d x = g.origin + g.dx * Vec3d(i + 0.5, j + 0.5, k + 0.5);
            x[a] -= 0.5 * g.dx;
            const double phi = B.distance(x);
            candidates.push_back({std::uint8_t(a), i, j, k, phi});
            if (a == 1) yShare += std::clamp(0.5 - phi / g.dx, 0.0, 1.0);
          }
    }
    yShare *= g.dx * g.dx * g.dx;
    const double offset = B.volume > 0 && B.area > 0 ? (yShare - B.volume) / B.area : 0.0;
    for (const Candidate& c : candidates) {
      const int a = c.axis;
      const double s = std::clamp(0.5 - (c.phi + offset) / g.dx, 0.0, 1.0);
      if (!(s > 0.0)) continue;
      // A Solid cell on either side keeps the face a wall.
      int idx[3] = {c.i, c.j, c.k};
      const std::size_t cHigh = cellIndex(idx[0], idx[1], idx[2]);
      idx[a] -= 1;
      const std::size_t cLow = cellIndex(idx[0], idx[1], idx[2]);
      if (kind.data[cHigh] == kSolid || kind.data[cLow] == kSolid) continue;
      const int fx = vel[a]->nx, fy = vel[a]->ny;
      hits.push_back({std::uint8_t(a), std::uint32_t(std::size_t(c.i) + std::size_t(fx) * (std::size_t(c.j) + std::size_t(fy) * std::size_t(c.k))),
                      std::uint32_t(b), float(s)});
    }
  }
  std::sort(hits.begin(), hits.end(), [](const Hit& x, const Hit& y) {
    return x.axis != y.axis ? x.axis < y.axis : x.face != y.face ? x.face < y.face : x.s != y.s ? x.s > y.s : x.body < y.body;
  });
  std::vector<std::pair<std::uint32_t, std::array<double, 6>>> cols;
  std::vector<std::vector<std::pair<std::uint32_t, std::array<double, 6>>>> perBody(bodies.size());
  std::vector<std::uint32_t> touched;
  for (std::size_t h = 0; h < hits.size(); ++h) {
    if (h > 0 && hits[h].axis == hits[h - 1].axis && hits[h].face == hits[h - 1].face) continue;  // the larger s won
    const Hit& H = hits[h];
    const int a = H.axis;
    const RigidCouplingBody& B = bodies[H.body];
    const int fx = vel[a]->nx, fy = vel[a]->ny;
    const int i = int(H.face % std::uint32_t(fx)), j = int((H.face / std::uint32_t(fx)) % std::uint32_t(fy)),
              k = int(H.face / (std::uint32_t(fx) * std::uint32_t(fy)));
    Vec3d x = g.origin + g.dx * Vec3d(i + 0.5, j + 0.5, k + 0.5);
    x[a] -= 0.5 * g.dx;
    const Vec3d r = x - B.centre;
    const double s = H.s;
    const double ub = (B.velocity + B.omega.cross(r))[a];
    float& uf = vel[a]->data[H.face];
    uf = float((1.0 - s) * double(uf) + s * ub);
    wt[a]->data[H.face] = float((1.0 - s) * double(wt[a]->data[H.face]));
    Vec3d e = Vec3d::Zero();
    e[a] = 1.0;
    const Vec3d m = r.cross(e);
    int idx[3] = {i, j, k};
    const std::uint32_t cHigh = std::uint32_t(cellIndex(idx[0], idx[1], idx[2]));
    idx[a] -= 1;
    const std::uint32_t cLow = std::uint32_t(cellIndex(idx[0], idx[1], idx[2]));
    // Outward from the low cell +e, from the high cell -e.
    perBody[H.body].push_back({cLow, {s * e[0], s * e[1], s * e[2], s * m[0], s * m[1], s * m[2]}});
    perBody[H.body].push_back({cHigh, {-s * e[0], -s * e[1], -s * e[2], -s * m[0], -s * m[1], -s * m[2]}});
    touched.push_back(cLow);
    touched.push_back(cHigh);
  }
  const double scale = rhoRef * g.dx * g.dx * g.dx;
  for (std::size_t b = 0; b < bodies.size(); ++b) {
    auto& list = perBody[b];
    std::stable_sort(list.begin(), list.end(), [](const auto& x, const auto& y) { return x.first < y.first; });
    LowRankTerm& t = terms[b];
    for (const auto& [c, jv] : list) {
      if (!t.cells.empty() && t.cells.back() == c) {
        for (int d = 0; d < 6; ++d) t.J.back()[std::size_t(d)] += jv[std::size_t(d)];
      } else {
        t.cells.push_back(c);
        t.J.push_back(jv);
      }
    }
    const RigidCouplingBody& B = bodies[b];
    const Eigen::Matrix3d Iinv = B.inertia.inverse();
    t.C.fill(0.0);
    for (int d = 0; d < 3; ++d) t.C[std::size_t(7 * d)] = scale / B.mass;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) t.C[std::size_t(6 * (3 + r) + 3 + c)] = scale * 0.5 * (Iinv(r, c) + Iinv(c, r));
  }
  // Unknowns whose every face is now closed (a body's inside) leave the system.
  std::sort(touched.begin(), touched.end());
  touched.erase(std::unique(touched.begin(), touched.end()), touched.end());
  for (const std::uint32_t c : touched) {
    if (kind.data[c] != kFluid) continue;
    const int i = int(c % std::uint32_t(g.nx)), j = int((c / std::uint32_t(g.nx)) % std::uint32_t(g.ny)),
              k = int(c / (std::uint32_t(g.nx) * std::uint32_t(g.ny)));
    const int idx[3] = {i, j, k};
    bool open = false;
    for (int a = 0; a < 3 && !open; ++a)
      for (int side = 0; side < 2 && !open; ++side) {
        int f[3] = {i, j, k};
        f[a] += side;
        if (f[a] == 0 || f[a] == n[a]) {
          open = boundary[std::size_t(2 * a + side)] == BoundaryKind::Open;
          continue;
        }
        int nb[3] = {idx[0], idx[1], idx[2]};
        nb[a] += side ? 1 : -1;
        open = (*wt[a])(f[0], f[1], f[2]) > 0.0f && kind.data[cellIndex(nb[0], nb[1], nb[2])] != kSolid;
      }
    if (!open) kind.data[c] = kSolid;
  }
}

void addShellCouplingNodes(const GridShape& g, const Array3u8& kind, double rhoRef, const std::vector<ShellFaceHit>& hits,
                           const std::vector<double>& nodeMass, const std::vector<Vec3d>& nodeVelocity, Array3f& u,
                           Array3f& v, Array3f& w, std::vector<LowRankTerm>& terms, std::vector<std::uint32_t>& termNode) {
  Array3f* vel[3] = {&u, &v, &w};
  auto cellIndex = [&](int i, int j, int k) { return std::size_t(i) + std::size_t(g.nx) * (std::size_t(j) + std::size_t(g.ny) * std::size_t(k)); };
  // (node, cell, axis, +-w) entries, then one term per node with its cells merged.
  struct Entry {
    std::uint32_t node, cell;
    int axis;
    double value;
  };
  std::vector<Entry> entries;
  for (const ShellFaceHit& h : hits) {
    const int a = h.axis;
    Array3f& U = *vel[a];
    const int fx = U.nx, fy = U.ny;
    const int i = int(h.face % std::size_t(fx)), j = int((h.face / std::size_t(fx)) % std::size_t(fy)),
              k = int(h.face / (std::size_t(fx) * std::size_t(fy)));
    int idx[3] = {i, j, k};
    const std::uint32_t cHigh = std::uint32_t(cellIndex(idx[0], idx[1], idx[2]));
    idx[a] -= 1;
    const std::uint32_t cLow = std::uint32_t(cellIndex(idx[0], idx[1], idx[2]));
    double uf = 0.0;
    for (int n = 0; n < h.count; ++n) uf += h.weight[std::size_t(n)] * nodeVelocity[h.node[std::size_t(n)]][a];
    U.data[h.face] = float(uf);
    if (kind.data[cHigh] == kSolid || kind.data[cLow] == kSolid) continue;
    for (int n = 0; n < h.count; ++n) {
      const std::uint32_t node = h.node[std::size_t(n)];
      if (!(nodeMass[node] > 0)) continue;
      entries.push_back({node, cLow, a, h.weight[std::size_t(n)]});
      entries.push_back({node, cHigh, a, -h.weight[std::size_t(n)]});
    }
  }
  std::stable_sort(entries.begin(), entries.end(), [](const Entry& x, const Entry& y) {
    return x.node != y.node ? x.node < y.node : x.cell < y.cell;
  });
  const double scale = rhoRef * g.dx * g.dx * g.dx;
  for (std::size_t e = 0; e < entries.size(); ++e) {
    if (e == 0 || entries[e].node != entries[e - 1].node) {
      terms.emplace_back();
      termNode.push_back(entries[e].node);
      for (int d = 0; d < 3; ++d) terms.back().C[std::size_t(7 * d)] = scale / nodeMass[entries[e].node];
    }
    LowRankTerm& t = terms.back();
    if (t.cells.empty() || t.cells.back() != entries[e].cell) {
      t.cells.push_back(entries[e].cell);
      t.J.push_back({0, 0, 0, 0, 0, 0});
    }
    t.J.back()[std::size_t(entries[e].axis)] += entries[e].value;
  }
}

RigidWrench rigidCouplingWrench(const GridShape& g, const LowRankTerm& term, const Array3f& pressure) {
  RigidWrench out;
  for (std::size_t c = 0; c < term.cells.size(); ++c) {
    const double p = pressure.data[term.cells[c]];
    const auto& J = term.J[c];
    out.force += p * Vec3d(J[0], J[1], J[2]);
    out.torque += p * Vec3d(J[3], J[4], J[5]);
  }
  out.force *= g.dx * g.dx;
  out.torque *= g.dx * g.dx;
  return out;
}

void PressureSampler::build(const CouplingSolveInput& in, const Array3f& pressure, const Array3f* surfacePhi) {
  g_ = *in.grid;
  const Array3f* phi = in.liquidPhi;  // the solve's: the ghost-fluid extension into the air
  surfacePhi_ = surfacePhi ? surfacePhi : in.liquidPhi;
  const int nx = g_.nx, ny = g_.ny, nz = g_.nz;
  px_ = nx + 2;
  py_ = ny + 2;
  pz_ = nz + 2;
  p_.assign(std::size_t(px_) * py_ * pz_, 0.0);
  const Array3u8& kind = *in.kind;
  auto P = [&](int i, int j, int k) -> double& {
    return p_[std::size_t(i + 1) + std::size_t(px_) * (std::size_t(j + 1) + std::size_t(py_) * std::size_t(k + 1))];
  };
  auto cell = [&](int i, int j, int k) { return std::size_t(i) + std::size_t(nx) * (std::size_t(j) + std::size_t(ny) * std::size_t(k)); };
  parallelBlocks(std::size_t(nz), 1, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < ny; ++j)
        for (int i = 0; i < nx; ++i)
          if (kind.data[cell(i, j, k)] == kFluid) P(i, j, k) = pressure.data[cell(i, j, k)];
  });
  // Air next to the liquid: the ghost-fluid line through p = 0 at the sub-cell surface; Solid: the mean of
  // the unknown neighbours (a zero normal derivative).
  const int off[6][3] = {{-1, 0, 0}, {1, 0, 0}, {0, -1, 0}, {0, 1, 0}, {0, 0, -1}, {0, 0, 1}};
  // (reads the solve's pressure and the kinds only, writes each cell's own value: parallel over slabs)
  parallelBlocks(std::size_t(nz), 1, [&](std::size_t k0, std::size_t k1) {
  for (int k = int(k0); k < int(k1); ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        const std::uint8_t kc = kind.data[cell(i, j, k)];
        if (kc == kFluid) continue;
        double sum = 0;
        int count = 0;
        for (const auto& o : off) {
          const int a = i + o[0], b = j + o[1], c = k + o[2];
          if (a < 0 || b < 0 || c < 0 || a >= nx || b >= ny || c >= nz) continue;
          const std::size_t n = cell(a, b, c);
          if (kind.data[n] != kFluid) continue;
          if (kc == kAir && phi) {
            const double pl = ghostFluidCellPhi(phi->ptr(), kind.ptr(), nx, ny, nz, n, kGhostFluidThetaMin);
            const double pa = phi->data[cell(i, j, k)];
            if (!(pl < 0) || !(pa >= 0)) continue;
            const double theta = std::clamp(pl / (pl - pa), double(kGhostFluidThetaMin), 1.0);
            sum += pressure.data[n] * (theta - 1.0) / theta;
          } else {
            sum += pressure.data[n];
          }
          ++count;
        }
        if (kc == kSolid || kc == kAir) P(i, j, k) = count ? sum / count : 0.0;
      }
  });
  // The ghost ring, one axis after the other so that edges and corners are filled too. A wall's ghost
  // continues the cell inward by p_n = rho (u_old - 0) / dt, u_old at the first interior face.
  const double rdt = in.density * g_.dx / in.dt;
  const Array3f* vel[3] = {in.u, in.v, in.w};
  const int n[3] = {nx, ny, nz};
  for (int axis = 0; axis < 3; ++axis) {
    // Transverse ranges: axes done before this one include their ghost layers.
    int lo[3], hi[3];
    for (int d = 0; d < 3; ++d) {
      lo[d] = d < axis ? -1 : 0;
      hi[d] = d < axis ? n[d] : n[d] - 1;
    }
    for (int side = 0; side < 2; ++side) {
      const BoundaryKind bk = in.boundary[2 * axis + side];
      lo[axis] = hi[axis] = side == 0 ? 0 : n[axis] - 1;
      for (int k = lo[2]; k <= hi[2]; ++k)
        for (int j = lo[1]; j <= hi[1]; ++j)
          for (int i = lo[0]; i <= hi[0]; ++i) {
            double ghost = 0.0;
            if (bk == BoundaryKind::Wall) {
              // The first interior face along the axis, its transverse indices clamped into the grid.
              int f[3] = {std::clamp(i, 0, nx - 1), std::clamp(j, 0, ny - 1), std::clamp(k, 0, nz - 1)};
              f[axis] = side == 0 ? std::min(1, n[axis]) : std::max(n[axis] - 1, 0);
              const double uold = (*vel[axis])(f[0], f[1], f[2]);
              const double pc = P(i, j, k);
              ghost = side == 0 ? pc - rdt * uold : pc + rdt * uold;
            }
            int g[3] = {i, j, k};
            g[axis] = side == 0 ? -1 : n[axis];
            P(g[0], g[1], g[2]) = ghost;
          }
    }
  }
}

double PressureSampler::sample(const Vec3d& x) const {
  const Vec3d rel = x - g_.origin, size = g_.size();
  if ((rel.array() < 0.0).any() || (rel.array() > size.array()).any()) return 0.0;
  if (surfacePhi_ && sampleCells(g_, *surfacePhi_, x) >= 0.0f) return 0.0;
  const Vec3d q = (x - g_.origin) / g_.dx - Vec3d::Constant(0.5);
  const int n[3] = {g_.nx, g_.ny, g_.nz};
  int i0[3];
  double f[3];
  for (int d = 0; d < 3; ++d) {
    const double qd = std::clamp(q[d], -1.0, double(n[d]));
    i0[d] = std::min(int(std::floor(qd)), n[d] - 1);
    f[d] = qd - i0[d];
  }
  double s = 0;
  for (int c = 0; c < 8; ++c) {
    const int a = c & 1, b = (c >> 1) & 1, e = (c >> 2) & 1;
    const double wgt = (a ? f[0] : 1 - f[0]) * (b ? f[1] : 1 - f[1]) * (e ? f[2] : 1 - f[2]);
    s += wgt * at(i0[0] + a, i0[1] + b, i0[2] + e);
  }
  return s;
}

Vec3d PressureSampler::gradientAtCell(const Array3u8& kind, int i, int j, int k) const {
  const double pc = at(i, j, k);
  const int n[3] = {g_.nx, g_.ny, g_.nz};
  Vec3d grad;
  for (int a = 0; a < 3; ++a) {
    double side[2];
    for (int s = 0; s < 2; ++s) {
      int q[3] = {i, j, k};
      q[a] += s ? 1 : -1;
      if (q[a] < 0 || q[a] >= n[a]) { side[s] = at(q[0], q[1], q[2]); continue; }  // the ghost ring
      const std::uint8_t kn = kind(q[0], q[1], q[2]);
      side[s] = kn == kFluid ? at(q[0], q[1], q[2]) : kn == kAir ? 0.0 : pc;
    }
    grad[a] = (side[1] - side[0]) / (2.0 * g_.dx);
  }
  return grad;
}

void pressureAccelerations(const PressureSampler& p, const Array3u8& kind, const GridShape& g,
                           double density, const std::vector<Vec3f>& nodes, std::vector<double>& accel) {
  accel.assign(3 * nodes.size(), 0.0);
  const int n[3] = {g.nx, g.ny, g.nz};
  parallelBlocks(nodes.size(), 1024, [&](std::size_t lo, std::size_t hi) {
    for (std::size_t a = lo; a < hi; ++a) {
      const Vec3d q = (nodes[a].cast<double>() - g.origin) / g.dx - Vec3d::Constant(0.5);
      int i0[3];
      double f[3];
      for (int d = 0; d < 3; ++d) {
        i0[d] = int(std::floor(q[d]));
        f[d] = q[d] - i0[d];
      }
      Vec3d grad = Vec3d::Zero();
      double wsum = 0.0;
      for (int c = 0; c < 8; ++c) {
        const int idx[3] = {i0[0] + (c & 1), i0[1] + ((c >> 1) & 1), i0[2] + ((c >> 2) & 1)};
        if (idx[0] < 0 || idx[1] < 0 || idx[2] < 0 || idx[0] >= n[0] || idx[1] >= n[1] || idx[2] >= n[2]) continue;
        const std::size_t cell = std::size_t(idx[0]) + std::size_t(g.nx) * (std::size_t(idx[1]) + std::size_t(g.ny) * std::size_t(idx[2]));
        if (kind.data[cell] != kFluid) continue;
        const double wgt = ((c & 1) ? f[0] : 1 - f[0]) * (((c >> 1) & 1) ? f[1] : 1 - f[1]) * (((c >> 2) & 1) ? f[2] : 1 - f[2]);
        if (!(wgt > 0)) continue;
        grad += wgt * p.gradientAtCell(kind, idx[0], idx[1], idx[2]);
        wsum += wgt;
      }
      if (!(wsum > 0)) continue;
      const Vec3d acc = -grad / (wsum * density);
      for (int d = 0; d < 3; ++d) accel[3 * a + std::size_t(d)] = acc[d];
    }
  });
}

Vec3d surfacePressureForces(const PressureSampler& p, const std::vector<Vec3f>& vertices,
                            const std::vector<std::array<int, 3>>& triangles, std::vector<Vec3d>& vertexForce) {
  vertexForce.assign(vertices.size(), Vec3d::Zero());
  Vec3d total = Vec3d::Zero();
  for (const auto& t : triangles) {
    const Vec3d a = vertices[std::size_t(t[0])].cast<double>(), b = vertices[std::size_t(t[1])].cast<double>(),
                c = vertices[std::size_t(t[2])].cast<double>();
    // (b - a) x (c - a) / 2 is the area times the outward normal.
    const Vec3d an = 0.5 * (b - a).cross(c - a);
    const Vec3d f = -p.sample((a + b + c) / 3.0) * an;
    for (int k = 0; k < 3; ++k) vertexForce[std::size_t(t[std::size_t(k)])] += f / 3.0;
    total += f;
  }
  return total;
}

}  // namespace mb
