#include "engine/solve/poisson.h"

#include "engine/core/parallel.h"

#include <cmath>
#include <stdexcept>

namespace mb {

namespace {
constexpr std::uint8_t kFluid = std::uint8_t(CellKind::Fluid);
constexpr std::uint8_t kSolid = std::uint8_t(CellKind::Solid);
constexpr std::uint8_t kAir = std::uint8_t(CellKind::Air);
constexpr std::size_t kRunBlock = 256;  // runs per block of the per-component sums (fixed: determinism)
}  // namespace

void buildPoissonSystem(const Array3u8& kind, const DomainBoundary& boundary, PoissonSystem& s,
                        float openGhostWeight) {
  const int nx = kind.nx, ny = kind.ny, nz = kind.nz;
  if (nx <= 0 || ny <= 0 || nz <= 0) throw std::invalid_argument("buildPoissonSystem: empty grid");
  s.nx = nx; s.ny = ny; s.nz = nz;
  s.boundary = boundary;
  s.kind = kind;
  s.openGhostWeight = openGhostWeight;
  s.ghostFluid = false;
  s.diag.resize(nx, ny, nz, 0.0f);
  s.invDiag.resize(nx, ny, nz, 0.0f);
  s.zeroRow.assign(std::size_t(nx), 0.0);
  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * ny;
  const bool open[6] = {boundary[0] == BoundaryKind::Open, boundary[1] == BoundaryKind::Open,
                        boundary[2] == BoundaryKind::Open, boundary[3] == BoundaryKind::Open,
                        boundary[4] == BoundaryKind::Open, boundary[5] == BoundaryKind::Open};

  // Diagonal, and for each Fluid cell whether it touches a Dirichlet value (Air or Open ghost).
  // component[] first marks Fluid cells: -3 touches a Dirichlet value, -2 does not (-1 off Fluid); the
  // flood fill below then overwrites them with component ids. Reused between calls (no fresh pages).
  s.component.assign(s.cellCount(), -1);
  std::int32_t* label = s.component.data();
  std::size_t fluid = 0;
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        const std::size_t c = kind.index(i, j, k);
        if (kind.data[c] != kFluid) continue;
        ++fluid;
        float count = 0.0f;
        bool dir = false;
        // Neighbour n: inside -> counts unless Solid (Air also marks Dirichlet); outside -> counts only on
        // an Open side (ghost p = 0).
        auto visit = [&](bool inside, std::size_t n, bool sideOpen) {
          if (inside) {
            const std::uint8_t kn = kind.data[n];
            if (kn == kSolid) return;
            ++count;
            if (kn == kAir) dir = true;
          } else if (sideOpen) {
            count += openGhostWeight;
            dir = true;
          }
        };
        visit(i > 0, c - 1, open[0]);
        visit(i < nx - 1, c + 1, open[1]);
        visit(j > 0, c - sy, open[2]);
        visit(j < ny - 1, c + sy, open[3]);
        visit(k > 0, c - sz, open[4]);
        visit(k < nz - 1, c + sz, open[5]);
        s.diag.data[c] = count;
        s.invDiag.data[c] = count > 0.0f ? 1.0f / count : 0.0f;
        label[c] = dir ? -3 : -2;
      }
  s.fluidCount = fluid;

  // Connected components of Fluid cells (6-connected), by an explicit-stack flood fill.
  std::vector<std::uint8_t> enclosed;  // per component
  std::vector<std::size_t> stack;
  std::int32_t components = 0;
  for (std::size_t c0 = 0; c0 < s.cellCount(); ++c0) {
    if (label[c0] > -2) continue;
    const std::int32_t id = components++;
    bool dir = false;
    if (label[c0] == -3) dir = true;
    label[c0] = id;
    stack.assign(1, c0);
    while (!stack.empty()) {
      const std::size_t c = stack.back();
      stack.pop_back();
      const int i = int(c % sy), j = int((c / sy) % std::size_t(ny)), k = int(c / sz);
      auto push = [&](bool inside, std::size_t n) {
        if (inside && label[n] <= -2) {
          if (label[n] == -3) dir = true;
          label[n] = id;
          stack.push_back(n);
        }
      };
      push(i > 0, c - 1); push(i < nx - 1, c + 1);
      push(j > 0, c - sy); push(j < ny - 1, c + sy);
      push(k > 0, c - sz); push(k < nz - 1, c + sz);
    }
    enclosed.push_back(dir ? 0 : 1);
  }

  // Runs of enclosed components, grouped per component, each group in linear order.
  std::vector<std::int32_t> compIndex(std::size_t(components), -1);
  int enclosedCount = 0;
  for (std::int32_t c = 0; c < components; ++c)
    if (enclosed[std::size_t(c)]) compIndex[std::size_t(c)] = enclosedCount++;
  std::vector<std::vector<CellRun>> runs(static_cast<std::size_t>(enclosedCount));
  s.enclosedCellCounts.assign(std::size_t(enclosedCount), 0);
  for (std::size_t row = 0; row < std::size_t(ny) * nz; ++row) {
    const std::size_t base = row * sy;
    int i = 0;
    while (i < nx) {
      const std::int32_t l = label[base + std::size_t(i)];
      if (l < 0 || compIndex[std::size_t(l)] < 0) { ++i; continue; }
      int e = i + 1;
      while (e < nx && label[base + std::size_t(e)] == l) ++e;
      const int ci = compIndex[std::size_t(l)];
      runs[std::size_t(ci)].push_back(CellRun{base + std::size_t(i), std::uint32_t(e - i)});
      s.enclosedCellCounts[std::size_t(ci)] += std::size_t(e - i);
      i = e;
    }
  }
  s.enclosedRuns.clear();
  s.enclosedOffsets.assign(1, 0);
  for (auto& r : runs) {
    s.enclosedRuns.insert(s.enclosedRuns.end(), r.begin(), r.end());
    s.enclosedOffsets.push_back(s.enclosedRuns.size());
  }
  if (enclosedCount == 0) s.enclosedOffsets.clear();
}

void applyGhostFluid(PoissonSystem& s, const Array3f& liquidPhi, float thetaMin) {
  const int nx = s.nx, ny = s.ny, nz = s.nz;
  if (liquidPhi.nx != nx || liquidPhi.ny != ny || liquidPhi.nz != nz || liquidPhi.size() != s.cellCount())
    throw std::invalid_argument("applyGhostFluid: liquidPhi has the wrong shape");
  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * ny;
  const bool open[6] = {s.boundary[0] == BoundaryKind::Open, s.boundary[1] == BoundaryKind::Open,
                        s.boundary[2] == BoundaryKind::Open, s.boundary[3] == BoundaryKind::Open,
                        s.boundary[4] == BoundaryKind::Open, s.boundary[5] == BoundaryKind::Open};
  const std::uint8_t* kind = s.kind.ptr();
  const float* phi = liquidPhi.ptr();
  float* diag = s.diag.ptr();
  float* inv = s.invDiag.ptr();
  const float ghost = s.openGhostWeight;
  parallelBlocks(std::size_t(ny) * nz, poissonRowGrain(nx), [&](std::size_t r0, std::size_t r1) {
    for (std::size_t r = r0; r < r1; ++r) {
      const int j = int(r % std::size_t(ny)), k = int(r / std::size_t(ny));
      for (int i = 0; i < nx; ++i) {
        const std::size_t c = r * sy + std::size_t(i);
        if (kind[c] != kFluid) continue;
        // The same neighbour order as buildPoissonSystem; an Air neighbour weighs 1/theta.
        float count = 0.0f;
        bool air = false;
        auto visit = [&](bool inside, std::size_t n, bool sideOpen) {
          if (inside) {
            const std::uint8_t kn = kind[n];
            if (kn == kSolid) return;
            if (kn == kAir) { count += ghostFluidWeight(phi[c], phi[n], thetaMin); air = true; }
            else ++count;
          } else if (sideOpen) {
            count += ghost;
          }
        };
        visit(i > 0, c - 1, open[0]);
        visit(i < nx - 1, c + 1, open[1]);
        visit(j > 0, c - sy, open[2]);
        visit(j < ny - 1, c + sy, open[3]);
        visit(k > 0, c - sz, open[4]);
        visit(k < nz - 1, c + sz, open[5]);
        if (!air) continue;
        diag[c] = count;
        inv[c] = 1.0f / count;
      }
    }
  });
  s.ghostFluid = true;
}

template <class T>
void applyPoisson(const PoissonSystem& s, const T* x, T* y) {
  const std::size_t rows = std::size_t(s.ny) * s.nz;
  parallelBlocks(rows, poissonRowGrain(s.nx), [&](std::size_t r0, std::size_t r1) {
    for (std::size_t r = r0; r < r1; ++r) {
      const StencilRow<T> R = stencilRow(s, x, r);
      poissonApplyRow(s.nx, s.diag.ptr() + R.base, R.c, R.ym, R.yp, R.zm, R.zp, y + R.base);
    }
  });
}

template <class T>
void removeEnclosedMeans(const PoissonSystem& s, T* v) {
  const int comps = s.enclosedComponentCount();
  for (int c = 0; c < comps; ++c) {
    const CellRun* runs = s.enclosedRuns.data() + s.enclosedOffsets[std::size_t(c)];
    const std::size_t nr = s.enclosedOffsets[std::size_t(c) + 1] - s.enclosedOffsets[std::size_t(c)];
    auto sumRuns = [&](std::size_t a, std::size_t b) {
      double acc = 0.0;
      for (std::size_t r = a; r < b; ++r) {
        const T* p = v + runs[r].begin;
        double a0 = 0, a1 = 0;
        std::uint32_t i = 0;
        for (; i + 1 < runs[r].length; i += 2) { a0 += double(p[i]); a1 += double(p[i + 1]); }
        if (i < runs[r].length) a0 += double(p[i]);
        acc += a0 + a1;
      }
      return acc;
    };
    auto subtract = [&](std::size_t a, std::size_t b, T mean) {
      for (std::size_t r = a; r < b; ++r) {
        T* p = v + runs[r].begin;
        for (std::uint32_t i = 0; i < runs[r].length; ++i) p[i] -= mean;
      }
    };
    if (nr > kRunBlock) {
      const double sum = deterministicSum(nr, kRunBlock, sumRuns);
      const T mean = T(sum / double(s.enclosedCellCounts[std::size_t(c)]));
      parallelBlocks(nr, kRunBlock, [&](std::size_t a, std::size_t b) { subtract(a, b, mean); });
    } else {
      const double sum = sumRuns(0, nr);
      subtract(0, nr, T(sum / double(s.enclosedCellCounts[std::size_t(c)])));
    }
  }
}

template void applyPoisson<float>(const PoissonSystem&, const float*, float*);
template void applyPoisson<double>(const PoissonSystem&, const double*, double*);
template void removeEnclosedMeans<float>(const PoissonSystem&, float*);
template void removeEnclosedMeans<double>(const PoissonSystem&, double*);

}  // namespace mb
