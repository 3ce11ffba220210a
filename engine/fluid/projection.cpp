#include "engine/fluid/projection.h"

#include "engine/core/parallel.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <sstream>
#include <stdexcept>
#include <type_traits>

namespace mb {

namespace {

constexpr std::uint8_t kFluid = std::uint8_t(CellKind::Fluid);
constexpr std::uint8_t kSolid = std::uint8_t(CellKind::Solid);
constexpr std::uint8_t kAir = std::uint8_t(CellKind::Air);

void checkShape(const Array3f& a, int x, int y, int z, const char* what) {
  if (a.nx != x || a.ny != y || a.nz != z || a.size() != std::size_t(x) * y * z)
    throw std::invalid_argument(std::string("PressureProjector::project: ") + what + " has the wrong shape");
}

/// Collects the solid faces of one axis in increasing index order: a face is solid if a Solid cell is on
/// either side, it lies on a Wall side of the domain, or its weight (if `weight` is given) is 0. Runs once
/// per cell-kind pattern (every substep of a moving solid), parallel over face planes.
template <int axis>
void collectSolidFaces(int nx, int ny, int nz, const std::uint8_t* kind, const DomainBoundary& bc,
                       const float* weight, std::vector<std::vector<std::size_t>>& parts, std::vector<std::size_t>& out) {
  const int fx = nx + (axis == 0), fy = ny + (axis == 1), fz = nz + (axis == 2);
  const std::size_t csy = std::size_t(nx), csz = std::size_t(nx) * ny;
  const int n = axis == 0 ? nx : (axis == 1 ? ny : nz);
  const bool wallLo = bc[std::size_t(2 * axis)] == BoundaryKind::Wall;
  const bool wallHi = bc[std::size_t(2 * axis + 1)] == BoundaryKind::Wall;
  const std::size_t step = axis == 0 ? 1 : (axis == 1 ? csy : csz);
  collectInOrder(std::size_t(fz), parts, out, [&](std::size_t plane, std::vector<std::size_t>& list) {
    const int k = int(plane);
    std::size_t face = std::size_t(fx) * std::size_t(fy) * std::size_t(k);
    for (int j = 0; j < fy; ++j)
      for (int i = 0; i < fx; ++i, ++face) {
        const int a = axis == 0 ? i : (axis == 1 ? j : k);  // position along the axis: face between a-1, a
        const std::size_t cell = std::size_t(i) + csy * std::size_t(j) + csz * std::size_t(k);
        bool solid = (a == 0 && wallLo) || (a == n && wallHi);
        if (a > 0 && kind[cell - step] == kSolid) solid = true;
        if (a < n && kind[cell] == kSolid) solid = true;
        if (weight && !(weight[face] > 0.0f)) solid = true;
        if (solid) list.push_back(face);
      }
  });
}

/// Collects the faces of one axis between a Fluid and an Air cell (inside the domain), in increasing face
/// order, leaving out closed faces (weight 0, when `weight` is given). Runs once per pattern (every substep
/// of a liquid), parallel over face planes.
template <int axis>
void collectSurfaceFaces(int nx, int ny, int nz, const std::uint8_t* kind, const float* weight,
                         std::vector<std::vector<FreeSurfaceFace>>& parts, std::vector<FreeSurfaceFace>& out) {
  const int fx = nx + (axis == 0), fy = ny + (axis == 1), fz = nz + (axis == 2);
  const std::size_t csy = std::size_t(nx), csz = std::size_t(nx) * ny;
  const int n = axis == 0 ? nx : (axis == 1 ? ny : nz);
  const std::size_t step = axis == 0 ? 1 : (axis == 1 ? csy : csz);
  collectInOrder(std::size_t(fz), parts, out, [&](std::size_t plane, std::vector<FreeSurfaceFace>& list) {
    const int k = int(plane);
    std::size_t face = std::size_t(fx) * std::size_t(fy) * std::size_t(k);
    for (int j = 0; j < fy; ++j)
      for (int i = 0; i < fx; ++i, ++face) {
        const int a = axis == 0 ? i : (axis == 1 ? j : k);
        if (a == 0 || a == n) continue;
        if (weight && !(weight[face] > 0.0f)) continue;
        const std::size_t hi = std::size_t(i) + csy * std::size_t(j) + csz * std::size_t(k), lo = hi - step;
        if (kind[lo] == kFluid && kind[hi] == kAir) list.push_back({face, lo, hi, +1});
        else if (kind[lo] == kAir && kind[hi] == kFluid) list.push_back({face, hi, lo, -1});
      }
  });
}

/// Copies the box [lo, hi) of a full-grid array into `box` (resized to the box).
template <class T>
void gatherBox(const Array3<T>& full, const int* lo, const int* hi, Array3<T>& box) {
  const int bx = hi[0] - lo[0], by = hi[1] - lo[1], bz = hi[2] - lo[2];
  if (!(box.nx == bx && box.ny == by && box.nz == bz && box.size() == std::size_t(bx) * by * bz)) box.resize(bx, by, bz);
  parallelBlocks(std::size_t(bz), 1, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < by; ++j)
        std::copy_n(&full.data[full.index(lo[0], lo[1] + j, lo[2] + k)], bx, &box.data[box.index(0, j, k)]);
  });
}

/// Copies the faces of the box [lo, hi) (cells) of full-grid face weights into `box` (the box's face layouts).
void gatherBoxFaces(const FaceWeights& full, const int* lo, const int* hi, FaceWeights& box) {
  const int hiX[3] = {hi[0] + 1, hi[1], hi[2]}, hiY[3] = {hi[0], hi[1] + 1, hi[2]}, hiZ[3] = {hi[0], hi[1], hi[2] + 1};
  gatherBox(full.x, lo, hiX, box.x);
  gatherBox(full.y, lo, hiY, box.y);
  gatherBox(full.z, lo, hiZ, box.z);
}

bool sameWeights(const FaceWeights& a, const FaceWeights& b) {
  auto same = [](const Array3f& x, const Array3f& y) {
    return x.sameShape(y) && x.size() == y.size() && std::memcmp(x.ptr(), y.ptr(), x.size() * sizeof(float)) == 0;
  };
  return same(a.x, b.x) && same(a.y, b.y) && same(a.z, b.z);
}

/// Bounding box of the Fluid cells, grown by one cell and clamped to the grid ([lo, hi) per axis); false
/// when there is no Fluid cell. Order-free min/max, so the same box at any thread count.
bool fluidBox(const Array3u8& kind, int* lo, int* hi) {
  const int nx = kind.nx, ny = kind.ny, nz = kind.nz;
  struct Box { int lo[3], hi[3]; };
  const Box none{{nx, ny, nz}, {-1, -1, -1}};
  const Box b = deterministicReduce<Box>(
      std::size_t(nz), 1, none,
      [&](std::size_t k0, std::size_t k1) {
        Box r = none;
        for (int k = int(k0); k < int(k1); ++k)
          for (int j = 0; j < ny; ++j) {
            const std::uint8_t* row = kind.ptr() + kind.index(0, j, k);
            for (int i = 0; i < nx; ++i)
              if (row[i] == kFluid) {
                r.lo[0] = std::min(r.lo[0], i); r.hi[0] = std::max(r.hi[0], i);
                r.lo[1] = std::min(r.lo[1], j); r.hi[1] = std::max(r.hi[1], j);
                r.lo[2] = std::min(r.lo[2], k); r.hi[2] = std::max(r.hi[2], k);
              }
          }
        return r;
      },
      [](const Box& a, const Box& c) {
        Box r;
        for (int d = 0; d < 3; ++d) { r.lo[d] = std::min(a.lo[d], c.lo[d]); r.hi[d] = std::max(a.hi[d], c.hi[d]); }
        return r;
      });
  if (b.hi[0] < 0) return false;
  const int n[3] = {nx, ny, nz};
  for (int d = 0; d < 3; ++d) {
    lo[d] = std::max(0, b.lo[d] - 1);
    hi[d] = std::min(n[d], b.hi[d] + 2);
  }
  return true;
}

}  // namespace

void liquidCellKinds(const Array3f& phi, const Array3u8* solidMarks, Array3u8& kind) {
  if (solidMarks && (solidMarks->nx != phi.nx || solidMarks->ny != phi.ny || solidMarks->nz != phi.nz))
    throw std::invalid_argument("liquidCellKinds: solidMarks has the wrong shape");
  if (!(kind.nx == phi.nx && kind.ny == phi.ny && kind.nz == phi.nz && kind.size() == phi.size()))
    kind.resize(phi.nx, phi.ny, phi.nz);
  const float* p = phi.ptr();
  const std::uint8_t* sm = solidMarks ? solidMarks->ptr() : nullptr;
  std::uint8_t* k = kind.ptr();
  parallelBlocks(phi.size(), std::size_t(1) << 16, [&](std::size_t a, std::size_t e) {
    for (std::size_t c = a; c < e; ++c)
      k[c] = (sm && sm[c] == kSolid) ? kSolid : (p[c] < 0.0f ? kFluid : kAir);
  });
}

void PressureProjector::setOptions(const ProjectionOptions& o) {
  if (!(o.tolerance > 0) || o.maxIterations < 1) throw std::invalid_argument("ProjectionOptions: tolerance > 0, maxIterations >= 1");
  options_ = o;
}

ProjectionStats PressureProjector::project(const GridShape& shape, const Array3u8& cellKind, const DomainBoundary& bc,
                                           double dt, double density, Array3f& u, Array3f& v, Array3f& w,
                                           Array3f& pressure, const Array3f* source, const Array3f* solidU,
                                           const Array3f* solidV, const Array3f* solidW, const FaceWeights* weights) {
  return projectImpl(shape, cellKind, bc, nullptr, dt, density, u, v, w, pressure, source, solidU, solidV, solidW,
                     weights);
}

ProjectionStats PressureProjector::projectFreeSurface(const GridShape& shape, const Array3f& liquidPhi,
                                                      const Array3u8& solidMarks, const DomainBoundary& bc, double dt,
                                                      double density, Array3f& u, Array3f& v, Array3f& w,
                                                      Array3f& pressure, const Array3f* source, const Array3f* solidU,
                                                      const Array3f* solidV, const Array3f* solidW,
                                                      const FaceWeights* weights) {
  const auto t0 = std::chrono::steady_clock::now();
  if (liquidPhi.nx != shape.nx || liquidPhi.ny != shape.ny || liquidPhi.nz != shape.nz ||
      liquidPhi.size() != shape.cellCount())
    throw std::invalid_argument("PressureProjector::projectFreeSurface: liquidPhi has the wrong shape");
  if (solidMarks.nx != shape.nx || solidMarks.ny != shape.ny || solidMarks.nz != shape.nz)
    throw std::invalid_argument("PressureProjector::projectFreeSurface: solidMarks has the wrong shape");
  liquidCellKinds(liquidPhi, &solidMarks, liquidKind_);
  ProjectionStats st = projectImpl(shape, liquidKind_, bc, &liquidPhi, dt, density, u, v, w, pressure, source,
                                   solidU, solidV, solidW, weights);
  st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return st;
}

ProjectionStats PressureProjector::projectImpl(const GridShape& shape, const Array3u8& cellKind,
                                               const DomainBoundary& bc, const Array3f* liquidPhi, double dt,
                                               double density, Array3f& u, Array3f& v, Array3f& w,
                                               Array3f& pressure, const Array3f* source, const Array3f* solidU,
                                               const Array3f* solidV, const Array3f* solidW,
                                               const FaceWeights* weights) {
  const auto t0 = std::chrono::steady_clock::now();
  const int nx = shape.nx, ny = shape.ny, nz = shape.nz;
  if (cellKind.nx != nx || cellKind.ny != ny || cellKind.nz != nz)
    throw std::invalid_argument("PressureProjector::project: cellKind has the wrong shape");
  // Ghost fluid only with a liquid phi; with ghostFluid off, phi only made the kinds (theta = 1).
  const bool ghost = liquidPhi && options_.ghostFluid;
  if (!(dt > 0) || !(density > 0) || !(shape.dx > 0))
    throw std::invalid_argument("PressureProjector::project: dt, density and dx must be positive");
  checkShape(u, nx + 1, ny, nz, "u");
  checkShape(v, nx, ny + 1, nz, "v");
  checkShape(w, nx, ny, nz + 1, "w");
  if (source) checkShape(*source, nx, ny, nz, "divergenceSource");
  if (solidU) checkShape(*solidU, nx + 1, ny, nz, "solidU");
  if (solidV) checkShape(*solidV, nx, ny + 1, nz, "solidV");
  if (solidW) checkShape(*solidW, nx, ny, nz + 1, "solidW");
  const bool weighted = weights && !weights->empty();
  if (weighted) {
    checkShape(weights->x, nx + 1, ny, nz, "weights.x");
    checkShape(weights->y, nx, ny + 1, nz, "weights.y");
    checkShape(weights->z, nx, ny, nz + 1, "weights.z");
  }
  ProjectionStats st;

  // Re-run the setup only for a new pattern (shape, sides, cell kinds, face weights).
  const bool samePattern = nx == nx_ && ny == ny_ && nz == nz_ && bc == boundary_ && ghost == ghost_ &&
                           std::memcmp(kind_.ptr(), cellKind.ptr(), cellKind.size()) == 0 &&
                           weighted == weighted_ && (!weighted || sameWeights(*weights, weights_));
  if (!samePattern) {
    if (weighted) validateFaceWeights(*weights, nx, ny, nz, "PressureProjector::project");
    nx_ = nx; ny_ = ny; nz_ = nz; boundary_ = bc; kind_ = cellKind; ghost_ = ghost;
    weighted_ = weighted;
    if (weighted) weights_ = *weights;
    else weights_ = FaceWeights{};
    mgpcgReady_ = cholmodReady_ = false;
    // Every entry of rhs_ and phi_ is written before it is read (the right-hand side for every cell, the
    // solve's or the box's full solution), so a new pattern on the same grid keeps them as they are.
    if (!(rhs_.nx == nx && rhs_.ny == ny && rhs_.nz == nz && rhs_.size() == kind_.size())) {
      rhs_.resize(nx, ny, nz, 0.0);
      phi_.resize(nx, ny, nz, 0.0);
    }
    zeroRow_.assign(std::size_t(nx), 0.0);
    const float* wf[3] = {weighted ? weights_.x.ptr() : nullptr, weighted ? weights_.y.ptr() : nullptr,
                          weighted ? weights_.z.ptr() : nullptr};
    collectSolidFaces<0>(nx, ny, nz, cellKind.ptr(), bc, wf[0], solidParts_, solidFaces_[0]);
    collectSolidFaces<1>(nx, ny, nz, cellKind.ptr(), bc, wf[1], solidParts_, solidFaces_[1]);
    collectSolidFaces<2>(nx, ny, nz, cellKind.ptr(), bc, wf[2], solidParts_, solidFaces_[2]);
    for (int a = 0; a < 3; ++a) surfaceFaces_[a].clear();
    if (ghost) {
      collectSurfaceFaces<0>(nx, ny, nz, cellKind.ptr(), wf[0], surfaceParts_, surfaceFaces_[0]);
      collectSurfaceFaces<1>(nx, ny, nz, cellKind.ptr(), wf[1], surfaceParts_, surfaceFaces_[1]);
      collectSurfaceFaces<2>(nx, ny, nz, cellKind.ptr(), wf[2], surfaceParts_, surfaceFaces_[2]);
    }
    for (int a = 0; a < 3; ++a) surfaceValues_[a].resize(surfaceFaces_[a].size());
  }
  const bool direct = options_.method == ProjectionOptions::Method::Cholmod;
  // With the ghost fluid the direct factor depends on phi (its diagonal), so it is redone every call.
  if (direct && (!cholmodReady_ || ghost)) {
    buildPoissonSystem(cellKind, bc, directSys_, 1.0f, weighted_ ? &weights_ : nullptr);
    if (ghost) applyGhostFluid(directSys_, *liquidPhi, options_.thetaMin);
    cholmod_.setup(directSys_);
    resid_.resize(nx, ny, nz, 0.0);
    cholmodReady_ = true;
    st.setupDone = true;
  }
  MgpcgOptions mo;
  mo.tolerance = options_.tolerance;
  mo.maxIterations = options_.maxIterations;
  // A liquid's Poisson unknowns are its Fluid cells; Air is Dirichlet. MGPCG then works on the Fluid
  // cells' bounding box grown by one cell of Air or Solid: the system, the hierarchy and every CG vector
  // shrink with the liquid (a dam break's column fills a quarter of its tank). The box's sides inside the
  // grid are Open (Dirichlet ghosts), which the margin keeps away from every Fluid cell, so the finest
  // operator is the full grid's restricted to the box; the domain's own sides keep their kinds.
  // The same holds for any system with Air cells whose Fluid cells leave part of the grid out (the air
  // band next to a liquid's surface, makeAirBandDivergenceFree); a smoke fills the grid (not boxed).
  if (!direct && !mgpcgReady_) {
    boxed_ = fluidBox(cellKind, boxLo_, boxHi_) &&
             (ghost || boxLo_[0] > 0 || boxLo_[1] > 0 || boxLo_[2] > 0 || boxHi_[0] < nx || boxHi_[1] < ny || boxHi_[2] < nz);
    if (boxed_) {
      const int n[3] = {nx, ny, nz};
      DomainBoundary boxBc = bc;
      for (int a = 0; a < 3; ++a) {
        if (boxLo_[a] > 0) boxBc[std::size_t(2 * a)] = BoundaryKind::Open;
        if (boxHi_[a] < n[a]) boxBc[std::size_t(2 * a + 1)] = BoundaryKind::Open;
      }
      gatherBox(cellKind, boxLo_, boxHi_, boxKind_);
      if (ghost) gatherBox(*liquidPhi, boxLo_, boxHi_, boxPhi_);
      if (weighted_) gatherBoxFaces(weights_, boxLo_, boxHi_, boxWeights_);
      mgpcg_.setup(boxKind_, boxBc, mo, ghost ? &boxPhi_ : nullptr, options_.thetaMin,
                   weighted_ ? &boxWeights_ : nullptr);
    } else {
      mgpcg_.setup(cellKind, bc, mo, ghost ? liquidPhi : nullptr, options_.thetaMin, weighted_ ? &weights_ : nullptr);
    }
    mgpcgReady_ = true;
    st.setupDone = true;
  } else if (!direct && ghost) {
    // Same pattern (so the same box), new sub-cell positions.
    if (boxed_) {
      gatherBox(*liquidPhi, boxLo_, boxHi_, boxPhi_);
      mgpcg_.updateGhostFluid(boxPhi_, options_.thetaMin);
    } else {
      mgpcg_.updateGhostFluid(*liquidPhi, options_.thetaMin);
    }
  }
  if (!direct) {
    MgpcgOptions cur = mgpcg_.options();
    cur.tolerance = mo.tolerance;
    cur.maxIterations = mo.maxIterations;
    mgpcg_.setOptions(cur);
  }

  const std::uint8_t* kind = cellKind.ptr();
  // 1. Solid faces take the solid's normal velocity (0 without solid velocities).
  Array3f* vel[3] = {&u, &v, &w};
  imposeSolidFaces(u, v, w, solidU, solidV, solidW);

  // 2. Right-hand side in unit spacing: A phi = S dx - D u*, with D u* the face-difference sum and
  //    u = u* - (phi_high - phi_low) on every free face, phi = dt p / (rho dx).
  const double dx = shape.dx;
  const std::size_t fsyU = std::size_t(nx + 1), fszU = fsyU * ny;
  const std::size_t fsyV = std::size_t(nx), fszV = fsyV * (ny + 1);
  const std::size_t fsyW = std::size_t(nx), fszW = fsyW * ny;
  // The face-difference sum D u of the cells of row (j, k), in the same order of operations everywhere.
  struct FaceRows {
    const float *u, *v0, *v1, *w0, *w1;
    double sum(int i) const {
      return (double(u[i + 1]) - double(u[i])) + (double(v1[i]) - double(v0[i])) + (double(w1[i]) - double(w0[i]));
    }
  };
  auto faceRows = [&](int j, int k) {
    const float* V = v.ptr() + fsyV * j + fszV * k;
    const float* W = w.ptr() + fsyW * j + fszW * k;
    return FaceRows{u.ptr() + fsyU * j + fszU * k, V, V + fsyV, W, W + fszW};
  };
  const std::size_t csy = std::size_t(nx), csz = std::size_t(nx) * std::size_t(ny);
  const float* src = source ? source->ptr() : nullptr;
  double* rhs = rhs_.ptr();
  parallelBlocks(std::size_t(nz), 1, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k)
      for (int j = 0; j < ny; ++j) {
        const FaceRows F = faceRows(j, k);
        const std::size_t c0 = csy * std::size_t(j) + csz * std::size_t(k);
        for (int i = 0; i < nx; ++i) {
          const std::size_t c = c0 + std::size_t(i);
          rhs[c] = kind[c] == kFluid ? (src ? double(src[c]) * dx : 0.0) - F.sum(i) : 0.0;
        }
      }
  });

  // 3. Solve.
  if (direct) {
    cholmod_.solve(rhs_, phi_);
    st.iterations = 0;
    // True residual of the direct solve (cheap beside the factorization; keeps the stats honest).
    double* bp = resid_.ptr();
    std::copy(rhs_.data.begin(), rhs_.data.end(), resid_.data.begin());
    removeEnclosedMeans(directSys_, bp);
    double bb = 0.0, rr = 0.0;
    for (std::size_t c = 0; c < resid_.size(); ++c) bb += bp[c] * bp[c];
    applyPoisson(directSys_, static_cast<const double*>(phi_.ptr()), rhs);  // rhs_ is no longer needed
    bool finite = true;
    for (std::size_t c = 0; c < resid_.size(); ++c) {
      const double d = bp[c] - rhs[c];
      rr += d * d;
      finite = finite && std::isfinite(phi_.data[c]);
    }
    if (!finite || !std::isfinite(rr))
      throw std::runtime_error("pressure solve: non-finite solution of the direct (CHOLMOD) solve");
    st.relativeResidual = bb > 0.0 ? std::sqrt(rr / bb) : 0.0;
  } else {
    MgpcgStats ms;
    if (boxed_) {
      gatherBox(rhs_, boxLo_, boxHi_, boxRhs_);
      ms = mgpcg_.solve(boxRhs_, boxX_);
      // phi is 0 off the box (Air, Solid): clear it, then put the box's solution in place.
      std::fill(phi_.data.begin(), phi_.data.end(), 0.0);
      const int bx = boxHi_[0] - boxLo_[0], by = boxHi_[1] - boxLo_[1], bz = boxHi_[2] - boxLo_[2];
      parallelBlocks(std::size_t(bz), 1, [&](std::size_t k0, std::size_t k1) {
        for (int k = int(k0); k < int(k1); ++k)
          for (int j = 0; j < by; ++j)
            std::copy_n(&boxX_.data[boxX_.index(0, j, k)], bx,
                        &phi_.data[phi_.index(boxLo_[0], boxLo_[1] + j, boxLo_[2] + k)]);
      });
    } else {
      ms = mgpcg_.solve(rhs_, phi_);
    }
    st.iterations = ms.iterations;
    st.relativeResidual = ms.relativeResidual;
    st.converged = ms.converged;
    if (!ms.finite) {
      std::ostringstream msg;
      msg << "pressure solve: non-finite residual at iteration " << ms.iterations;
      for (int k = 0; k < nz; ++k)
        for (int j = 0; j < ny; ++j)
          for (int i = 0; i < nx; ++i) {
            const std::size_t c = cellKind.index(i, j, k);
            if (kind[c] == kFluid && !std::isfinite(rhs[c])) {
              msg << " (first non-finite divergence at cell " << i << "," << j << "," << k << ")";
              throw std::runtime_error(msg.str());
            }
          }
      throw std::runtime_error(msg.str());
    }
  }

  // 4. u -= grad phi on free faces, from the double solution (rounding phi to float first would leave a
  //    divergence of ~eps * |phi| / lambda_min, far above the solver tolerance on large grids).
  //    Every face takes u -= phi_high - phi_low (phi is 0 off Fluid and at the Open ghosts, so faces between
  //    two non-Fluid cells do not change), then the solid faces get their solid velocity back: the same result
  //    as skipping them, without classifying faces in the loop.
  const double* phi = phi_.ptr();
  const double* zero = zeroRow_.data();
  // Fluid-Air faces (ghost fluid): the one-sided gradient (0 - phi_c) / theta, from u* before the pass below
  // overwrites them with the cell-centred difference; written back after it.
  const float* faceW[3] = {weighted_ ? weights_.x.ptr() : nullptr, weighted_ ? weights_.y.ptr() : nullptr,
                           weighted_ ? weights_.z.ptr() : nullptr};
  if (ghost) {
    const float* lphi = liquidPhi->ptr();
    const std::uint8_t* lkind = cellKind.ptr();
    const float thetaMin = options_.thetaMin;
    for (int axis = 0; axis < 3; ++axis) {
      const float* f = vel[axis]->ptr();
      const std::vector<FreeSurfaceFace>& faces = surfaceFaces_[axis];
      float* out = surfaceValues_[axis].data();
      parallelBlocks(faces.size(), std::size_t(1) << 14, [&](std::size_t a, std::size_t e) {
        for (std::size_t n = a; n < e; ++n) {
          const FreeSurfaceFace& sf = faces[n];
          // The operator's face term: 1/theta, times the face weight (in float, as in applyGhostFluid).
          const float pc = ghostFluidCellPhi(lphi, lkind, shape.nx, shape.ny, shape.nz, sf.fluidCell, thetaMin);
          const float g = ghostFluidWeight(pc, lphi[sf.airCell], thetaMin);
          const double wgt = double(faceW[axis] ? faceW[axis][sf.face] * g : g);
          out[n] = float(double(f[sf.face]) + double(sf.sign) * wgt * phi[sf.fluidCell]);
        }
      });
    }
  }
  auto subtractRow = [](int n, float* __restrict f, const double* lo, const double* hi) {
    for (int i = 0; i < n; ++i) f[i] = float(double(f[i]) - (hi[i] - lo[i]));
  };
  // With face weights: u_f -= w_f (phi_high - phi_low), the gradient of the weighted operator.
  auto subtractRowW = [](int n, float* __restrict f, const float* __restrict wr, const double* lo, const double* hi) {
    for (int i = 0; i < n; ++i) f[i] = float(double(f[i]) - double(wr[i]) * (hi[i] - lo[i]));
  };
  if (weighted_) parallelBlocks(std::size_t(nz + 1), 1, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k) {
      const double* plane = phi + csz * std::size_t(k);
      const double* below = k > 0 ? plane - csz : nullptr;
      if (k < nz)
        for (int j = 0; j <= ny; ++j) {
          if (j < ny) {  // x-faces of row (j, k)
            float* f = u.ptr() + fsyU * j + fszU * k;
            const float* wr = faceW[0] + fsyU * j + fszU * k;
            const double* p = plane + csy * std::size_t(j);
            f[0] = float(double(f[0]) - double(wr[0]) * (p[0] - 0.0));
            for (int i = 1; i < nx; ++i) f[i] = float(double(f[i]) - double(wr[i]) * (p[i] - p[i - 1]));
            f[nx] = float(double(f[nx]) - double(wr[nx]) * (0.0 - p[nx - 1]));
          }
          subtractRowW(nx, v.ptr() + fsyV * j + fszV * k, faceW[1] + fsyV * j + fszV * k,
                       j > 0 ? plane + csy * std::size_t(j - 1) : zero, j < ny ? plane + csy * std::size_t(j) : zero);
        }
      for (int j = 0; j < ny; ++j)
        subtractRowW(nx, w.ptr() + fsyW * j + fszW * k, faceW[2] + fsyW * j + fszW * k,
                     below ? below + csy * std::size_t(j) : zero, k < nz ? plane + csy * std::size_t(j) : zero);
    }
  });
  else parallelBlocks(std::size_t(nz + 1), 1, [&](std::size_t k0, std::size_t k1) {
    for (int k = int(k0); k < int(k1); ++k) {
      const double* plane = phi + csz * std::size_t(k);
      const double* below = k > 0 ? plane - csz : nullptr;
      if (k < nz)
        for (int j = 0; j <= ny; ++j) {
          if (j < ny) {  // x-faces of row (j, k): cells i-1 | i, ghost 0 beyond the sides
            float* f = u.ptr() + fsyU * j + fszU * k;
            const double* p = plane + csy * std::size_t(j);
            f[0] = float(double(f[0]) - (p[0] - 0.0));
            for (int i = 1; i < nx; ++i) f[i] = float(double(f[i]) - (p[i] - p[i - 1]));
            f[nx] = float(double(f[nx]) - (0.0 - p[nx - 1]));
          }
          // y-faces of row (j, k): cells (j-1) | j.
          subtractRow(nx, v.ptr() + fsyV * j + fszV * k, j > 0 ? plane + csy * std::size_t(j - 1) : zero,
                      j < ny ? plane + csy * std::size_t(j) : zero);
        }
      // z-faces of plane k: cells (k-1) | k.
      for (int j = 0; j < ny; ++j)
        subtractRow(nx, w.ptr() + fsyW * j + fszW * k, below ? below + csy * std::size_t(j) : zero,
                    k < nz ? plane + csy * std::size_t(j) : zero);
    }
  });
  imposeSolidFaces(u, v, w, solidU, solidV, solidW);
  if (ghost)
    for (int axis = 0; axis < 3; ++axis) {
      float* f = vel[axis]->ptr();
      const std::vector<FreeSurfaceFace>& faces = surfaceFaces_[axis];
      const float* val = surfaceValues_[axis].data();
      parallelBlocks(faces.size(), std::size_t(1) << 14, [&](std::size_t a, std::size_t e) {
        for (std::size_t n = a; n < e; ++n) f[faces[n].face] = val[n];
      });
    }

  // 5. Pressure output and the divergence left.
  if (pressure.nx != nx || pressure.ny != ny || pressure.nz != nz || pressure.size() != rhs_.size())
    pressure.resize(nx, ny, nz, 0.0f);  // every cell is written below
  const double toP = density * dx / dt;
  float* P = pressure.ptr();
  st.maxDivergence = deterministicReduce<double>(
      std::size_t(nz), 1, 0.0,
      [&](std::size_t k0, std::size_t k1) {
        double mx = 0.0;
        for (int k = int(k0); k < int(k1); ++k)
          for (int j = 0; j < ny; ++j) {
            const FaceRows F = faceRows(j, k);
            const std::size_t c0 = csy * std::size_t(j) + csz * std::size_t(k);
            for (int i = 0; i < nx; ++i) {
              const std::size_t c = c0 + std::size_t(i);
              if (kind[c] != kFluid) { P[c] = 0.0f; continue; }
              P[c] = float(phi[c] * toP);
              const double d = F.sum(i) / dx - (src ? double(src[c]) : 0.0);
              mx = std::max(mx, std::fabs(d));
              if (std::isnan(d)) mx = d;
            }
          }
        return mx;
      },
      [](double a, double b) { return (std::isnan(a) || std::isnan(b)) ? std::nan("") : std::max(a, b); });
  st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return st;
}

void PressureProjector::imposeSolidFaces(Array3f& u, Array3f& v, Array3f& w, const Array3f* solidU,
                                         const Array3f* solidV, const Array3f* solidW) const {
  Array3f* vel[3] = {&u, &v, &w};
  const Array3f* solidVel[3] = {solidU, solidV, solidW};
  for (int axis = 0; axis < 3; ++axis) {
    float* f = vel[axis]->ptr();
    const float* sv = solidVel[axis] ? solidVel[axis]->ptr() : nullptr;
    const std::vector<std::size_t>& faces = solidFaces_[axis];
    parallelBlocks(faces.size(), std::size_t(1) << 14, [&](std::size_t a, std::size_t e) {
      for (std::size_t n = a; n < e; ++n) f[faces[n]] = sv ? sv[faces[n]] : 0.0f;
    });
  }
}

std::size_t PressureProjector::extendLiquidVelocity(const GridShape& shape, const Array3f& liquidPhi, int bandCells,
                                                    Array3f& u, Array3f& v, Array3f& w, MacExtrapolationWorkspace& ws,
                                                    const Array3f* solidU, const Array3f* solidV,
                                                    const Array3f* solidW) const {
  const std::size_t written = extrapolateMacVelocity(shape, liquidPhi, bandCells, u, v, w, ws);
  // Air beyond the band carries no velocity: nothing reads it there, and the body forces would otherwise
  // accelerate it without bound (and with it shrink the CFL step).
  const float band = static_cast<float>(bandCells * shape.dx);
  Array3f* vel[3] = {&u, &v, &w};
  for (int a = 0; a < 3; ++a) {
    const float* fp = ws.facePhi[a].ptr();
    float* c = vel[a]->ptr();
    parallelBlocks(vel[a]->size(), std::size_t(1) << 15, [&](std::size_t lo, std::size_t hi) {
      for (std::size_t i = lo; i < hi; ++i)
        if (fp[i] > band) c[i] = 0.0f;
    });
  }
  // The extension does not know walls and obstacles: their faces take the solid's velocity again, or the
  // liquid would be advected through them.
  imposeSolidFaces(u, v, w, solidU, solidV, solidW);
  return written;
}

ProjectionStats makeAirBandDivergenceFree(const GridShape& shape, const Array3f& liquidPhi, const Array3u8& solidMarks,
                                          const DomainBoundary& boundary, int bandCells,
                                          const ProjectionOptions& options, Array3f& u, Array3f& v, Array3f& w,
                                          AirBandWorkspace& ws) {
  const int nx = liquidPhi.nx, ny = liquidPhi.ny, nz = liquidPhi.nz;
  if (liquidPhi.size() == 0) return {};
  if (!(ws.kind.nx == nx && ws.kind.ny == ny && ws.kind.nz == nz && ws.kind.size() == liquidPhi.size()))
    ws.kind.resize(nx, ny, nz);
  const bool solids = solidMarks.nx == nx && solidMarks.ny == ny && solidMarks.nz == nz && solidMarks.size() == liquidPhi.size();
  const float band = static_cast<float>(std::max(bandCells, 1) * shape.dx);
  const float* p = liquidPhi.ptr();
  const std::uint8_t* sm = solids ? solidMarks.ptr() : nullptr;
  std::uint8_t* k = ws.kind.ptr();
  // Liquid and solid cells are Solid for the band solve (all their faces held), the band's air is Fluid
  // (the unknowns), the air beyond it Air (q = 0).
  parallelBlocks(liquidPhi.size(), std::size_t(1) << 16, [&](std::size_t b, std::size_t e) {
    for (std::size_t c = b; c < e; ++c)
      k[c] = (sm && sm[c] == kSolid) || p[c] < 0.f ? kSolid : (p[c] <= band ? kFluid : kAir);
  });
  // The held faces keep their values: the projector's solid velocity is the velocity itself.
  auto copy = [](const Array3f& from, Array3f& to) {
    if (!to.sameShape(from)) to.resize(from.nx, from.ny, from.nz);
    parallelBlocks(from.size(), std::size_t(1) << 16, [&](std::size_t b, std::size_t e) {
      std::copy(from.data.begin() + std::ptrdiff_t(b), from.data.begin() + std::ptrdiff_t(e), to.data.begin() + std::ptrdiff_t(b));
    });
  };
  copy(u, ws.heldU);
  copy(v, ws.heldV);
  copy(w, ws.heldW);
  ProjectionOptions o = options;
  o.ghostFluid = false;
  // The band's pattern is new every substep: a direct factorization each time would cost far more than the
  // liquid's own solve; MGPCG's setup is a few percent of a solve.
  o.method = ProjectionOptions::Method::MGPCG;
  ws.projector.setOptions(o);
  // dt / rho = 1: q is a velocity potential (only its gradient is used).
  return ws.projector.project(shape, ws.kind, boundary, 1.0, 1.0, u, v, w, ws.potential, nullptr, &ws.heldU,
                              &ws.heldV, &ws.heldW);
}

}  // namespace mb
