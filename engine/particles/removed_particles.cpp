// Removed particles: ballistic droplets, collisions, reincorporation (see removed_particles.h).
#include "engine/particles/removed_particles.h"


#include <algorithm>
#include <array>
#include <atomic>
#include <limits>
#include <cmath>
#include <tuple>

#include "engine/core/parallel.h"
#include "engine/fluid/solid_raster.h"
#include "engine/particles/melt_particles.h"
#include "engine/grid/interpolate.h"

namespace mb {
namespace {

constexpr std::size_t kGrain = 4096;
constexpr std::uint8_t kStay = 0, kReincorporate = 1, kConvert = 2, kLeave = 3;

void ensureShape(Array3f& a, int nx, int ny, int nz) {
  if (a.nx != nx || a.ny != ny || a.nz != nz) a.resize(nx, ny, nz, 0.f);
}

/// Stable compaction of rp keeping the particles whose action is kStay.
void compactStaying(RemovedParticles& rp, const std::vector<std::uint8_t>& action) {
  std::size_t keep = 0;
  const std::size_t n = rp.size();
  for (std::size_t p = 0; p < n; ++p) {
    if (action[p] != kStay) continue;
    if (keep != p) {
      rp.position[keep] = rp.position[p];
      rp.velocity[keep] = rp.velocity[p];
      rp.radius[keep] = rp.radius[p];
    }
    ++keep;
  }
  rp.resize(keep);
}

}  // namespace

RemovedTransferStats transferRemovedParticles(const GridShape& g, const Array3f& u, const Array3f& v,
                                              const Array3f& w, ParticleSet& ps, RemovedParticles& rp) {
  RemovedTransferStats st;
  std::size_t keep = 0;
  const std::size_t n = ps.size();
  for (std::size_t p = 0; p < n; ++p) {
    if (ps.removed[p]) {
      // Only liquid escapes become droplets. A removed positive particle is air that escaped into the
      // liquid; the paper's liquid has no air phase to carry it (air is a void at p = 0), and it would
      // make no liquid if reincorporated, so it is deleted (Enright, Marschner, Fedkiw 2002 likewise keep
      // only the negative removed particles, as spray).
      if (ps.sign[p] < 0) {
        const Vec3d vel = sampleMacVelocity(g, u, v, w, ps.position[p].cast<double>());
        rp.push(ps.position[p], vel.cast<float>(), ps.radius[p]);
        ++st.moved;
      } else {
        ++st.dropped;
      }
      continue;
    }
    if (keep != p) {
      ps.position[keep] = ps.position[p];
      ps.radius[keep] = ps.radius[p]; ps.sign[keep] = ps.sign[p]; ps.removed[keep] = 0;
    }
    ++keep;
  }
  ps.resize(keep);
  return st;
}

std::size_t advanceRemovedParticles(const GridShape& g, const RemovedParticleOptions& opt, const Array3f* solidPhi,
                                    double dt, RemovedParticles& rp) {
  const std::size_t n = rp.size();
  if (n == 0) return 0;
  const bool solids = solidPhi && solidPhi->size() > 0;
  const SampleLayout sl = solids ? SampleLayout::cells(*solidPhi) : SampleLayout{};
  const float ox = float(g.origin.x()), oy = float(g.origin.y()), oz = float(g.origin.z());
  const float invDx = float(1.0 / g.dx), dx = float(g.dx);
  const float lo[3] = {ox, oy, oz};
  const float hi[3] = {float(g.origin.x() + g.dx * g.nx), float(g.origin.y() + g.dx * g.ny),
                       float(g.origin.z() + g.dx * g.nz)};
  const float gv[3] = {float(opt.gravity.x()), float(opt.gravity.y()), float(opt.gravity.z())};
  const float h = float(dt), half = 0.5f * float(dt) * float(dt), mu = float(opt.friction);
  auto solidAt = [&](const float* q) {
    return sampleIndex(*solidPhi, sl, (q[0] - ox) * invDx, (q[1] - oy) * invDx, (q[2] - oz) * invDx);
  };
  // Inelastic contact with Coulomb friction: the velocity into the surface (normal n, pointing out of
  // the solid) is removed; the tangential velocity loses at most mu times the removed normal speed.
  auto contact = [mu](float* vel, const float* nrm) {
    const float vn = vel[0] * nrm[0] + vel[1] * nrm[1] + vel[2] * nrm[2];
    if (vn >= 0) return;
    float t[3] = {vel[0] - vn * nrm[0], vel[1] - vn * nrm[1], vel[2] - vn * nrm[2]};
    const float tl = std::sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]);
    const float keep = tl > 0 ? std::max(0.f, 1.f - mu * (-vn) / tl) : 0.f;
    for (int a = 0; a < 3; ++a) vel[a] = keep * t[a];
  };
  std::vector<std::uint8_t> leave(n, kStay);
  parallelBlocks(n, kGrain, [&](std::size_t b, std::size_t e) {
    for (std::size_t p = b; p < e; ++p) {
      float x0[3], x[3], vel[3];
      for (int a = 0; a < 3; ++a) {
        x0[a] = rp.position[p][a];
        vel[a] = rp.velocity[p][a];
        x[a] = x0[a] + vel[a] * h + gv[a] * half;  // free flight, exact under constant gravity
        vel[a] += gv[a] * h;
      }
      const float r = rp.radius[p];
      bool out = false;
      for (int a = 0; a < 3; ++a) {
        const bool openLo = opt.boundary[2 * a] == BoundaryKind::Open, openHi = opt.boundary[2 * a + 1] == BoundaryKind::Open;
        // The sphere stays inside a wall side; a box thinner than the sphere keeps the centre mid-way.
        const float a0 = std::min(lo[a] + r, 0.5f * (lo[a] + hi[a])), a1 = std::max(hi[a] - r, 0.5f * (lo[a] + hi[a]));
        if (x[a] < a0) {
          if (openLo) { if (x[a] < lo[a]) out = true; continue; }
          x[a] = a0;
          float nrm[3] = {0, 0, 0};
          nrm[a] = 1;
          contact(vel, nrm);
        } else if (x[a] > a1) {
          if (openHi) { if (x[a] > hi[a]) out = true; continue; }
          x[a] = a1;
          float nrm[3] = {0, 0, 0};
          nrm[a] = -1;
          contact(vel, nrm);
        }
      }
      if (out) { leave[p] = kLeave; continue; }
      if (solids) {
        float s = solidAt(x);
        if (s < 0) {
          // Newton-like projection onto phi_s = 0 along the gradient of the trilinear interpolant
          // (central differences half a cell wide); a few steps since phi_s is only near a distance.
          float nrm[3] = {0, 0, 0};
          for (int it = 0; it < 4 && s < 0; ++it) {
            const float hh = 0.5f * dx;
            float q[3];
            for (int a = 0; a < 3; ++a) {
              q[0] = x[0]; q[1] = x[1]; q[2] = x[2];
              q[a] = x[a] + hh;
              const float sp = solidAt(q);
              q[a] = x[a] - hh;
              nrm[a] = (sp - solidAt(q)) / (2 * hh);
            }
            const float len = std::sqrt(nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]);
            if (!(len > 0)) break;
            for (int a = 0; a < 3; ++a) nrm[a] /= len;
            // Aim a hundredth of a cell beyond the surface so rounding cannot leave the centre on it.
            const float step = (0.01f * dx - s) / len;
            for (int a = 0; a < 3; ++a) x[a] += step * nrm[a];
            s = solidAt(x);
          }
          if (s < 0) {
            for (int a = 0; a < 3; ++a) { x[a] = x0[a]; vel[a] = 0; }
          } else {
            contact(vel, nrm);
          }
        }
      }
      for (int a = 0; a < 3; ++a) {
        rp.position[p][a] = x[a];
        rp.velocity[p][a] = vel[a];
      }
    }
  });
  std::size_t left = 0;
  for (std::uint8_t l : leave) left += l == kLeave;
  if (left) compactStaying(rp, leave);
  return left;
}

ReincorporationStats reincorporateRemovedParticles(const GridShape& g, const ParticleLevelSetOptions& opt,
                                                   Array3f& phi, RemovedParticles& rp, ParticleSet& ps,
                                                   RemovedWorkspace& ws) {
  ReincorporationStats st;
  // Forget the previous call's conversions (the mask is cleared where it was set, not over the grid).
  if (ws.converted.nx != g.nx || ws.converted.ny != g.ny || ws.converted.nz != g.nz) {
    ws.converted.resize(g.nx, g.ny, g.nz, 0);
  } else {
    for (std::uint32_t c : ws.convertedCells) ws.converted.data[c] = 0;
  }
  ws.convertedCells.clear();
  for (auto* a : {&ws.cx, &ws.cy, &ws.cz, &ws.cvx, &ws.cvy, &ws.cvz, &ws.cr}) a->clear();
  const std::size_t n = rp.size();
  if (n == 0) return st;
  ws.action.assign(n, kStay);
  const float ox = float(g.origin.x()), oy = float(g.origin.y()), oz = float(g.origin.z()), invDx = float(1.0 / g.dx);
  // Classification against the level set before any conversion (parallel, independent per particle).
  const int nx = g.nx, ny = g.ny, nz = g.nz;
  ws.cellOf.resize(n);
  parallelBlocks(n, kGrain, [&](std::size_t b, std::size_t e) {
    for (std::size_t p = b; p < e; ++p) {
      const float px = rp.position[p].x(), py = rp.position[p].y(), pz = rp.position[p].z(), r = rp.radius[p];
      const int i = std::clamp(int(std::floor((px - ox) * invDx)), 0, nx - 1);
      const int j = std::clamp(int(std::floor((py - oy) * invDx)), 0, ny - 1);
      const int k = std::clamp(int(std::floor((pz - oz) * invDx)), 0, nz - 1);
      ws.cellOf[p] = std::uint32_t(i + std::size_t(nx) * (j + std::size_t(ny) * k));
      // Back in the liquid once its sphere is inside it, phi < -r. PhysBAM rejoins at phi < r (a sphere
      // touching the liquid); measured here, that made the single vortex lose 1.65% of its area instead
      // of gaining 0.15% (a touching droplet rejoins as a negative particle outside the liquid, is
      // removed again, and never gathers into the cells it would convert), so the rule stays.
      // phi as the particle level set reads it (continued to the walls: a droplet landing in a film thinner
      // than half a cell is inside it).
      if (sampleCentresContinued(phi, (px - ox) * invDx, (py - oy) * invDx, (pz - oz) * invDx) < -r) ws.action[p] = kReincorporate;
    }
  });
  // Spray per cell (serial: the spray is small beside the grid, and the counts are then order-free).
  if (ws.count.nx != nx || ws.count.ny != ny || ws.count.nz != nz) ws.count.resize(nx, ny, nz, 0);
  for (std::uint32_t c : ws.counted) ws.count.data[c] = 0;
  ws.counted.clear();
  for (std::size_t p = 0; p < n; ++p) {
    if (ws.action[p] != kStay) continue;
    if (ws.count.data[ws.cellOf[p]]++ == 0) ws.counted.push_back(ws.cellOf[p]);
  }
  const double ppc = double(std::max(1, opt.particlesPerCell));
  // More than sprayConversionFraction * ppc: the cell's new phi = (1/2 - f) dx must be < 0, or the
  // projection counts the cell as air while its droplets have left the spray (at exactly one half the
  // converted volume vanished).
  const std::int32_t dense =
      std::max<std::int32_t>(1, std::int32_t(std::floor(opt.sprayConversionFraction * ppc)) + 1);
  const float rMin = float(opt.minRadiusCells * g.dx), rMax = float(opt.maxRadiusCells * g.dx);
  const std::size_t firstNew = ps.size();
  for (std::size_t p = 0; p < n; ++p) {
    const std::uint8_t a0 = ws.action[p];
    if (a0 == kStay && ws.count.data[ws.cellOf[p]] >= dense) ws.action[p] = kConvert;
    const std::uint8_t a = ws.action[p];
    if (a == kStay) continue;
    const float px = rp.position[p].x(), py = rp.position[p].y(), pz = rp.position[p].z(), r = rp.radius[p];
    if (a == kConvert) {
      ++st.converting;
      const std::uint32_t c = ws.cellOf[p];
      // The cell takes the liquid fraction its particles carry (the same value for each of them).
      const double f = std::min(1.0, ws.count.data[c] / ppc);
      const bool wasAir = phi.data[c] >= 0;
      phi.data[c] = std::min(phi.data[c], float((0.5 - f) * g.dx));
      if (wasAir && phi.data[c] < 0 && !ws.converted.data[c]) {
        ws.converted.data[c] = 1;
        ws.convertedCells.push_back(c);
      }
      ws.cx.push_back(px); ws.cy.push_back(py); ws.cz.push_back(pz);
      ws.cvx.push_back(rp.velocity[p].x()); ws.cvy.push_back(rp.velocity[p].y()); ws.cvz.push_back(rp.velocity[p].z());
      ws.cr.push_back(r);
    } else {
      ++st.reincorporated;
    }
    // Back in the particle level set as a negative particle (its radius is re-fitted by the next
    // adjustParticleRadii; until then it stays in Enright's admissible range).
    const std::size_t q = ps.size();
    ps.resize(q + 1);
    ps.position[q] = Vec3f(px, py, pz);
    ps.radius[q] = std::clamp(r, rMin, rMax);
    ps.sign[q] = -1;
    ps.removed[q] = 0;
  }
  st.cellsConverted = ws.convertedCells.size();
  // Air markers in a cell the droplets just made liquid would carve it out again at the next correction
  // (a melting solid's interior is air to the level set, and reseeding fills it with positive particles
  // before its melt arrives): the droplets say the cell is liquid now, so those markers leave (the next
  // transferRemovedParticles deletes them).
  if (!ws.convertedCells.empty()) {
    parallelBlocks(firstNew, kGrain, [&](std::size_t b, std::size_t e) {
      for (std::size_t q = b; q < e; ++q) {
        if (ps.sign[q] < 0 || ps.removed[q]) continue;
        const int i = std::clamp(int(std::floor((ps.position[q].x() - ox) * invDx)), 0, nx - 1);
        const int j = std::clamp(int(std::floor((ps.position[q].y() - oy) * invDx)), 0, ny - 1);
        const int k = std::clamp(int(std::floor((ps.position[q].z() - oz) * invDx)), 0, nz - 1);
        if (ws.converted(i, j, k)) ps.removed[q] = 1;
      }
    });
  }
  compactStaying(rp, ws.action);
  return st;
}

std::size_t writeConvertedFaceVelocities(const GridShape& g, const Array3f& phi, RemovedWorkspace& ws,
                                         Array3f& u, Array3f& v, Array3f& w) {
  const int nx = g.nx, ny = g.ny, nz = g.nz;
  ensureShape(ws.sumU, nx + 1, ny, nz); ensureShape(ws.weightU, nx + 1, ny, nz);
  ensureShape(ws.sumV, nx, ny + 1, nz); ensureShape(ws.weightV, nx, ny + 1, nz);
  ensureShape(ws.sumW, nx, ny, nz + 1); ensureShape(ws.weightW, nx, ny, nz + 1);
  for (auto [sum, wt, touched] : {std::tuple{&ws.sumU, &ws.weightU, &ws.touchedU},
                                  std::tuple{&ws.sumV, &ws.weightV, &ws.touchedV},
                                  std::tuple{&ws.sumW, &ws.weightW, &ws.touchedW}}) {
    for (std::uint32_t f : *touched) { sum->data[f] = 0; wt->data[f] = 0; }
    touched->clear();
  }
  if (ws.convertedCells.empty()) return 0;
  const float dx = float(g.dx);
  const Vec3f org = g.origin.cast<float>();
  // Old liquid: phi < 0 and not converted by the last reincorporation (conversion only lowers phi).
  auto oldLiquid = [&](int i, int j, int k) {
    if (i < 0 || j < 0 || k < 0 || i >= nx || j >= ny || k >= nz) return false;
    const std::size_t c = phi.index(i, j, k);
    return phi.data[c] < 0 && !ws.converted.data[c];
  };
  // Serial over the converting particles in their recorded order: float sums in a fixed order.
  for (std::size_t p = 0; p < ws.cx.size(); ++p) {
    const Vec3f xp(ws.cx[p], ws.cy[p], ws.cz[p]);
    const float vel[3] = {ws.cvx[p], ws.cvy[p], ws.cvz[p]};
    // The faces of the converted cell that holds the particle: the particle is within 1.23 dx of each, so
    // the weight 1 - d / (2 dx) is positive for all six.
    {
      const int i = std::clamp(int(std::floor((xp.x() - org.x()) / dx)), 0, nx - 1);
      const int j = std::clamp(int(std::floor((xp.y() - org.y()) / dx)), 0, ny - 1);
      const int k = std::clamp(int(std::floor((xp.z() - org.z()) / dx)), 0, nz - 1);
      if (!ws.converted(i, j, k)) continue;
      const int cell[3] = {i, j, k};
      Array3f* sums[3] = {&ws.sumU, &ws.sumV, &ws.sumW};
      Array3f* wts[3] = {&ws.weightU, &ws.weightV, &ws.weightW};
      std::vector<std::uint32_t>* touched[3] = {&ws.touchedU, &ws.touchedV, &ws.touchedW};
      for (int a = 0; a < 3; ++a)
        for (int side = 0; side < 2; ++side) {
          int nb[3] = {i, j, k};
          nb[a] += side ? 1 : -1;
          if (oldLiquid(nb[0], nb[1], nb[2])) continue;
          int f[3] = {i, j, k};
          f[a] += side;  // face index: the lower face of cell f along axis a
          Vec3f xf = org + dx * Vec3f(cell[0] + 0.5f, cell[1] + 0.5f, cell[2] + 0.5f);
          xf[a] = org[a] + dx * float(f[a]);
          const float wgt = std::max(0.f, 1.f - (xf - xp).norm() / (2.f * dx));
          if (!(wgt > 0)) continue;
          const std::size_t fi = sums[a]->index(f[0], f[1], f[2]);
          if (wts[a]->data[fi] == 0) touched[a]->push_back(std::uint32_t(fi));
          sums[a]->data[fi] += wgt * vel[a];
          wts[a]->data[fi] += wgt;
        }
    }
  }
  std::size_t written = 0;
  Array3f* outs[3] = {&u, &v, &w};
  const Array3f* sums[3] = {&ws.sumU, &ws.sumV, &ws.sumW};
  const Array3f* wts[3] = {&ws.weightU, &ws.weightV, &ws.weightW};
  const std::vector<std::uint32_t>* touched[3] = {&ws.touchedU, &ws.touchedV, &ws.touchedW};
  for (int a = 0; a < 3; ++a)
    for (std::uint32_t f : *touched[a]) {
      outs[a]->data[f] = sums[a]->data[f] / wts[a]->data[f];
      ++written;
    }
  return written;
}

namespace {

// The solid's outward normal in material space at X, from central differences of its level set one
// lattice unit apart; false where the differences vanish.
bool materialNormal(const MaterialGrid& phi, const BccLattice& lat, const Vec3d& X, Vec3d& nm) {
  const double h = lat.unit();
  for (int a = 0; a < 3; ++a) {
    Vec3d e1 = X, e0 = X;
    e1[a] += h;
    e0[a] -= h;
    nm[a] = sampleMaterialPhi(phi, lat, e1) - sampleMaterialPhi(phi, lat, e0);
  }
  if (!(nm.norm() > 0)) return false;
  nm.normalize();
  return true;
}

// A droplet's velocity after touching a surface of world normal nw moving at vs: its velocity relative to
// the surface loses its part into the surface, and the tangential part at most mu times that (Coulomb).
Vec3d contactVelocity(const Vec3d& vp, const Vec3d& vs, const Vec3d& nw, double friction) {
  Vec3d rel = vp - vs;
  const double vn = rel.dot(nw);
  if (vn < 0) {
    const Vec3d t = rel - vn * nw;
    const double tl = t.norm();
    rel = (tl > 0 ? std::max(0.0, 1.0 - friction * (-vn) / tl) : 0.0) * t;
  }
  return vs + rel;
}

}  // namespace

std::size_t collideRemovedParticlesWithSolid(const MaterialGrid& phi, const BccLattice& lat,
                                             const SolidPlacement& pl, double friction, RemovedParticles& rp) {
  const std::size_t n = rp.size();
  if (n == 0) return 0;
  const Eigen::Matrix3d R = pl.q.toRotationMatrix();
  const Vec3d lo = lat.origin, hi = lat.origin + lat.h0 * lat.cells.cast<double>();
  std::vector<std::uint8_t> hit(n, 0);
  parallelBlocks(n, kGrain, [&](std::size_t b, std::size_t e) {
    for (std::size_t p = b; p < e; ++p) {
      const Vec3d x(rp.position[p].cast<double>());
      const Vec3d X = R.transpose() * (x - pl.x) + pl.c;
      if ((X.array() <= lo.array()).any() || (X.array() >= hi.array()).any()) continue;
      const double d = sampleMaterialPhi(phi, lat, X);
      if (!(d < 0)) continue;
      Vec3d nm;
      if (!materialNormal(phi, lat, X, nm)) continue;
      const Vec3d Xs = X - d * nm;  // on the surface (phi is a distance)
      const Vec3d arm = R * (Xs - pl.c);
      const Vec3d xs = pl.x + arm, vs = pl.v + pl.omega.cross(arm), nw = R * nm;
      const Vec3d v = contactVelocity(rp.velocity[p].cast<double>(), vs, nw, friction);
      rp.position[p] = xs.cast<float>();
      rp.velocity[p] = v.cast<float>();
      hit[p] = 1;
    }
  });
  std::size_t c = 0;
  for (std::uint8_t v : hit) c += v;
  return c;
}

std::size_t collideRemovedParticlesWithDeformedSolid(const GridShape& g, const MaterialGrid& phi, const BccLattice& lat,
                                                     const TetMesh& mesh, const std::vector<double>& x,
                                                     const std::vector<double>& v, double friction, RemovedParticles& rp,
                                                     DeformedContactWorkspace& ws) {
  const std::size_t n = rp.size();
  if (n == 0 || mesh.tets.empty() || x.size() != 3 * mesh.nodeMaterial.size() || v.size() != x.size()) return 0;
  // The droplets by fluid cell, so each element visits only the droplets in the cells its box overlaps.
  const double inv = 1.0 / g.dx;
  auto cellOf = [&](const Vec3d& p, int a) {
    const int nn[3] = {g.nx, g.ny, g.nz};
    return std::clamp(int(std::floor((p[a] - g.origin[a]) * inv)), 0, nn[a] - 1);
  };
  auto key = [&](int i, int j, int k) {
    return std::uint32_t(std::size_t(i) + std::size_t(g.nx) * (std::size_t(j) + std::size_t(g.ny) * std::size_t(k)));
  };
  ws.keyed.resize(n);
  for (std::size_t p = 0; p < n; ++p) {
    const Vec3d xp(rp.position[p].cast<double>());
    ws.keyed[p] = {key(cellOf(xp, 0), cellOf(xp, 1), cellOf(xp, 2)), std::uint32_t(p)};
  }
  std::sort(ws.keyed.begin(), ws.keyed.end());
  Vec3d sprayLo = Vec3d::Constant(1e300), sprayHi = Vec3d::Constant(-1e300);
  for (std::size_t p = 0; p < n; ++p) {
    const Vec3d xp(rp.position[p].cast<double>());
    sprayLo = sprayLo.cwiseMin(xp);
    sprayHi = sprayHi.cwiseMax(xp);
  }
  constexpr int kNone = std::numeric_limits<int>::max();
  ws.element.assign(n, kNone);
  auto world = [&](int node) { return Vec3d(x[3 * std::size_t(node)], x[3 * std::size_t(node) + 1], x[3 * std::size_t(node) + 2]); };
  // Each droplet takes the lowest-numbered element that contains it (an atomic minimum: the same at any
  // thread count).
  parallelBlocks(mesh.tets.size(), 256, [&](std::size_t b, std::size_t e) {
    for (std::size_t t = b; t < e; ++t) {
      const auto& tet = mesh.tets[t];
      Vec3d xa[4];
      Vec3d lo = Vec3d::Constant(1e300), hi = Vec3d::Constant(-1e300);
      for (int a = 0; a < 4; ++a) {
        xa[a] = world(tet[std::size_t(a)]);
        lo = lo.cwiseMin(xa[a]);
        hi = hi.cwiseMax(xa[a]);
      }
      if ((hi.array() < sprayLo.array()).any() || (lo.array() > sprayHi.array()).any()) continue;
      for (int k = cellOf(lo, 2); k <= cellOf(hi, 2); ++k)
        for (int j = cellOf(lo, 1); j <= cellOf(hi, 1); ++j)
          for (int i = cellOf(lo, 0); i <= cellOf(hi, 0); ++i) {
            const std::uint32_t c = key(i, j, k);
            auto it = std::lower_bound(ws.keyed.begin(), ws.keyed.end(), std::make_pair(c, std::uint32_t(0)));
            for (; it != ws.keyed.end() && it->first == c; ++it) {
              const std::size_t p = it->second;
              std::array<double, 4> w;
              if (!tetBarycentric(xa[0], xa[1], xa[2], xa[3], rp.position[p].cast<double>(), w)) continue;
              if (*std::min_element(w.begin(), w.end()) < -1e-9) continue;
              std::atomic_ref<int> slot(ws.element[p]);
              int cur = slot.load(std::memory_order_relaxed);
              while (int(t) < cur && !slot.compare_exchange_weak(cur, int(t), std::memory_order_relaxed)) {
              }
            }
          }
    }
  });
  std::vector<std::uint8_t> hit(n, 0);
  parallelBlocks(n, kGrain, [&](std::size_t b, std::size_t e) {
    for (std::size_t p = b; p < e; ++p) {
      if (ws.element[p] == kNone) continue;
      const auto& tet = mesh.tets[std::size_t(ws.element[p])];
      Vec3d xa[4], Xa[4], va[4];
      for (int a = 0; a < 4; ++a) {
        const int node = tet[std::size_t(a)];
        xa[a] = world(node);
        Xa[a] = mesh.nodeMaterial[std::size_t(node)].cast<double>();
        va[a] = Vec3d(v[3 * std::size_t(node)], v[3 * std::size_t(node) + 1], v[3 * std::size_t(node) + 2]);
      }
      std::array<double, 4> w;
      if (!tetBarycentric(xa[0], xa[1], xa[2], xa[3], rp.position[p].cast<double>(), w)) continue;
      // The embedding (paper section IV): the same weights place the droplet in material space.
      Vec3d X = Vec3d::Zero();
      for (int a = 0; a < 4; ++a) X += w[std::size_t(a)] * Xa[a];
      const double d = sampleMaterialPhi(phi, lat, X);
      if (!(d < 0)) continue;
      Vec3d nm;
      if (!materialNormal(phi, lat, X, nm)) continue;
      const Vec3d Xs = X - d * nm;
      // Back to the world through the element's affine map (extended a little past it where the surface
      // point lies in a neighbour), and the normal through its inverse transpose: F = Dx Dm^-1, so
      // F^-T nm = Dx^-T Dm^T nm.
      std::array<double, 4> ws2;
      if (!tetBarycentric(Xa[0], Xa[1], Xa[2], Xa[3], Xs, ws2)) continue;
      Vec3d xs = Vec3d::Zero(), vs = Vec3d::Zero();
      for (int a = 0; a < 4; ++a) {
        xs += ws2[std::size_t(a)] * xa[a];
        vs += ws2[std::size_t(a)] * va[a];
      }
      Eigen::Matrix3d Dm, Dx;
      for (int a = 0; a < 3; ++a) {
        Dm.col(a) = Xa[a + 1] - Xa[0];
        Dx.col(a) = xa[a + 1] - xa[0];
      }
      Vec3d nw = Dx.transpose().inverse() * (Dm.transpose() * nm);
      if (!(nw.norm() > 0)) continue;
      nw.normalize();
      const Vec3d vel = contactVelocity(rp.velocity[p].cast<double>(), vs, nw, friction);
      rp.position[p] = xs.cast<float>();
      rp.velocity[p] = vel.cast<float>();
      hit[p] = 1;
    }
  });
  std::size_t c = 0;
  for (std::uint8_t h : hit) c += h;
  return c;
}

}  // namespace mb
