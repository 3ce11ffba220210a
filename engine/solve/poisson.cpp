#include "engine/solve/poisson.h"

#include "engine/core/parallel.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <type_traits>

namespace mb {

namespace {
constexpr std::uint8_t kFluid = std::uint8_t(CellKind::Fluid);
constexpr std::uint8_t kSolid = std::uint8_t(CellKind::Solid);
constexpr std::uint8_t kAir = std::uint8_t(CellKind::Air);
constexpr std::size_t kRunBlock = 256;  // runs per block of the per-component sums (fixed: determinism)

/// The weights of the six faces of cell i of row r (order -x, +x, -y, +y, -z, +z).
inline void cellFaceWeights(const FaceWeights& w, int nx, int ny, std::size_t r, int i, float* w6) {
  const std::size_t sx = std::size_t(nx), j = r % std::size_t(ny), k = r / std::size_t(ny);
  const std::size_t fx = r * (sx + 1) + std::size_t(i);
  const std::size_t fy = sx * (j + (std::size_t(ny) + 1) * k) + std::size_t(i);
  const std::size_t fz = r * sx + std::size_t(i);
  w6[0] = w.x.data[fx]; w6[1] = w.x.data[fx + 1];
  w6[2] = w.y.data[fy]; w6[3] = w.y.data[fy + sx];
  w6[4] = w.z.data[fz]; w6[5] = w.z.data[fz + sx * std::size_t(ny)];
}
}  // namespace

void validateFaceWeights(const FaceWeights& w, int nx, int ny, int nz, const char* who) {
  auto check = [who](const Array3f& a, int fx, int fy, int fz, const char* axis) {
    if (a.nx != fx || a.ny != fy || a.nz != fz || a.size() != std::size_t(fx) * fy * fz) {
      std::ostringstream m;
      m << who << ": FaceWeights::" << axis << " is " << a.nx << "x" << a.ny << "x" << a.nz << ", expected "
        << fx << "x" << fy << "x" << fz;
      throw std::invalid_argument(m.str());
    }
    const float* p = a.ptr();
    const std::size_t none = a.size();
    const std::size_t bad = deterministicReduce<std::size_t>(
        a.size(), std::size_t(1) << 16, none,
        [&](std::size_t b, std::size_t e) {
          // Branch-free over chunks (vectorizes); the index is looked for only in a chunk with a bad weight.
          constexpr std::size_t kChunk = 256;
          for (std::size_t c0 = b; c0 < e; c0 += kChunk) {
            const std::size_t c1 = std::min(e, c0 + kChunk);
            bool any = false;
            for (std::size_t c = c0; c < c1; ++c) any |= !(p[c] >= 0.0f) | (p[c] > std::numeric_limits<float>::max());
            if (any)
              for (std::size_t c = c0; c < c1; ++c)
                if (!(p[c] >= 0.0f) || !std::isfinite(p[c])) return c;
          }
          return none;
        },
        [](std::size_t x, std::size_t y) { return std::min(x, y); });
    if (bad == none) return;
    const std::size_t i = bad % std::size_t(fx), j = (bad / std::size_t(fx)) % std::size_t(fy),
                      k = bad / (std::size_t(fx) * std::size_t(fy));
    std::ostringstream m;
    m << who << ": face weight " << axis << "(" << i << "," << j << "," << k << ") = " << p[bad]
      << ": weights must be finite and >= 0";
    throw std::invalid_argument(m.str());
  };
  check(w.x, nx + 1, ny, nz, "x");
  check(w.y, nx, ny + 1, nz, "y");
  check(w.z, nx, ny, nz + 1, "z");
}

void buildPoissonSystem(const Array3u8& kind, const DomainBoundary& boundary, PoissonSystem& s,
                        float openGhostWeight, const FaceWeights* weights) {
  const int nx = kind.nx, ny = kind.ny, nz = kind.nz;
  if (nx <= 0 || ny <= 0 || nz <= 0) throw std::invalid_argument("buildPoissonSystem: empty grid");
  const bool weighted = weights && !weights->empty();
  if (weighted) {
    validateFaceWeights(*weights, nx, ny, nz, "buildPoissonSystem");
    if (weights != &s.weights) s.weights = *weights;  // copy-assignment keeps the allocation
  } else {
    s.weights = FaceWeights{};
  }
  s.weighted = weighted;
  const bool sameShape = s.nx == nx && s.ny == ny && s.nz == nz && s.diag.size() == kind.size() &&
                         s.invDiag.size() == kind.size() && s.component.size() == kind.size();
  s.nx = nx; s.ny = ny; s.nz = nz;
  s.boundary = boundary;
  s.kind = kind;  // copy-assignment keeps the allocation for an unchanged shape
  s.openGhostWeight = openGhostWeight;
  s.ghostFluid = false;
  // Every cell of diag, invDiag and component is written below: a fill is only needed for a new shape
  // (the allocation; a liquid changes the pattern every substep, not the shape).
  if (!sameShape) {
    s.diag.resize(nx, ny, nz, 0.0f);
    s.invDiag.resize(nx, ny, nz, 0.0f);
    s.component.assign(s.cellCount(), -1);
  }
  if (s.zeroRow.size() != std::size_t(nx)) s.zeroRow.assign(std::size_t(nx), 0.0);
  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * ny, rows = std::size_t(ny) * nz;
  const bool open[6] = {boundary[0] == BoundaryKind::Open, boundary[1] == BoundaryKind::Open,
                        boundary[2] == BoundaryKind::Open, boundary[3] == BoundaryKind::Open,
                        boundary[4] == BoundaryKind::Open, boundary[5] == BoundaryKind::Open};
  const std::uint8_t* kd = kind.ptr();
  float* diag = s.diag.ptr();
  float* inv = s.invDiag.ptr();
  std::int32_t* label = s.component.data();
  const std::size_t grain = poissonRowGrain(nx);

  // Pass 1 (parallel over rows): the diagonal, and per row the number of maximal x-runs of Fluid cells.
  // component[] temporarily marks Fluid cells -3 (touches a Dirichlet value: Air or an Open ghost) or -2.
  PoissonSetupWorkspace& ws = s.setupWork;
  ws.rowRunStart.resize(rows + 1);
  std::size_t* rowRuns = ws.rowRunStart.data();
  const FaceWeights& fw = s.weights;
  if (weighted) { ws.rowFacesOpen.resize(rows); s.rowUnit.resize(rows); }
  else s.rowUnit.clear();
  // The row pass, without weights or with them (instantiated twice: the unit one reads no weights).
  auto pass1 = [&](auto weightedTag) {
    constexpr bool W = decltype(weightedTag)::value;
    return deterministicReduce<std::size_t>(rows, grain, 0, [&](std::size_t r0, std::size_t r1) {
    std::size_t count = 0;
    for (std::size_t r = r0; r < r1; ++r) {
      const int j = int(r % std::size_t(ny)), k = int(r / std::size_t(ny));
      bool rowWeighted = false;
      if constexpr (W) {
        // Whether every face to the row below (y) and behind (z) is open: the run join can skip the scan.
        bool yOpen = true, zOpen = true;
        const float* wy = fw.y.ptr() + sy * (std::size_t(j) + (std::size_t(ny) + 1) * std::size_t(k));
        const float* wz = fw.z.ptr() + r * sy;
        for (int i = 0; i < nx; ++i) { yOpen = yOpen && wy[i] > 0.0f; zOpen = zOpen && wz[i] > 0.0f; }
        ws.rowFacesOpen[r] = std::uint8_t((yOpen ? 1 : 0) | (zOpen ? 2 : 0));
        bool unit = true;
        const float* wxr = fw.x.ptr() + r * (sy + 1);
        for (int i = 0; i < nx; ++i)
          unit = unit && wxr[i] == 1.0f && wy[i] == 1.0f && wy[sy + std::size_t(i)] == 1.0f && wz[i] == 1.0f &&
                 wz[sz + std::size_t(i)] == 1.0f;
        s.rowUnit[r] = std::uint8_t(unit && wxr[nx] == 1.0f);
        // A row of unit weights gives the same values with w = 1 (most rows of a weighted system): its
        // cells skip reading their six weights.
        rowWeighted = !s.rowUnit[r];
      }
      std::size_t runs = 0;
      bool prevFluid = false;
      for (int i = 0; i < nx; ++i) {
        const std::size_t c = r * sy + std::size_t(i);
        if (kd[c] != kFluid) { diag[c] = 0.0f; inv[c] = 0.0f; label[c] = -1; prevFluid = false; continue; }
        ++count;
        float w6[6] = {1.0f, 1.0f, 1.0f, 1.0f, 1.0f, 1.0f};
        if (rowWeighted) cellFaceWeights(fw, nx, ny, r, i, w6);
        // A run ends at a closed x-face as at a non-Fluid cell.
        runs += (prevFluid && w6[0] > 0.0f) ? 0 : 1;
        prevFluid = true;
        float cnt = 0.0f;
        bool dir = false;
        // Neighbour n across a face of weight wf: inside -> adds wf unless Solid (Air also marks Dirichlet);
        // outside -> adds wf times the ghost weight only on an Open side (ghost p = 0). A face of weight 0
        // adds nothing and reaches no Dirichlet value. The order is fixed: the float sum is the same on
        // every call (and w = 1 adds exactly what a count of 1 does).
        auto visit = [&](bool inside, std::size_t n, bool sideOpen, float wf) {
          if (!(wf > 0.0f)) return;
          if (inside) {
            const std::uint8_t kn = kd[n];
            if (kn == kSolid) return;
            cnt += wf;
            if (kn == kAir) dir = true;
          } else if (sideOpen) {
            cnt += wf * openGhostWeight;
            dir = true;
          }
        };
        visit(i > 0, c - 1, open[0], w6[0]);
        visit(i < nx - 1, c + 1, open[1], w6[1]);
        visit(j > 0, c - sy, open[2], w6[2]);
        visit(j < ny - 1, c + sy, open[3], w6[3]);
        visit(k > 0, c - sz, open[4], w6[4]);
        visit(k < nz - 1, c + sz, open[5], w6[5]);
        diag[c] = cnt;
        inv[c] = cnt > 0.0f ? 1.0f / cnt : 0.0f;
        label[c] = dir ? -3 : -2;
      }
      rowRuns[r] = runs;
    }
    return count;
  }, [](std::size_t a, std::size_t b) { return a + b; });
  };
  const std::size_t fluid = weighted ? pass1(std::true_type{}) : pass1(std::false_type{});
  s.fluidCount = fluid;

  // Row offsets of the runs (exclusive prefix sum, serial over rows: ny * nz entries).
  std::size_t total = 0;
  for (std::size_t r = 0; r < rows; ++r) { const std::size_t c = rowRuns[r]; rowRuns[r] = total; total += c; }
  rowRuns[rows] = total;

  // Pass 2 (parallel over rows): the runs themselves, in linear order, with their Dirichlet flag.
  ws.runX0.resize(total); ws.runX1.resize(total); ws.runDir.resize(total); ws.parent.resize(total);
  int* x0 = ws.runX0.data();
  int* x1 = ws.runX1.data();
  std::uint8_t* rdir = ws.runDir.data();
  std::uint32_t* parent = ws.parent.data();
  parallelBlocks(rows, grain, [&](std::size_t r0, std::size_t r1) {
    for (std::size_t r = r0; r < r1; ++r) {
      std::size_t u = rowRuns[r];
      if (u == rowRuns[r + 1]) continue;  // no Fluid in this row
      // Runs from the kind bytes (a quarter of the label bytes); labels are read at Fluid cells only.
      const std::uint8_t* kr = kd + r * sy;
      const std::int32_t* lr = label + r * sy;
      const float* wxr = weighted ? fw.x.ptr() + r * (sy + 1) : nullptr;  // x-face e is the low face of cell e
      int i = 0;
      while (i < nx) {
        if (kr[i] != kFluid) { ++i; continue; }
        int e = i;
        bool dir = false;
        if (wxr) {
          do { dir |= lr[e] == -3; ++e; } while (e < nx && kr[e] == kFluid && wxr[e] > 0.0f);
        } else {
          while (e < nx && kr[e] == kFluid) { dir |= lr[e] == -3; ++e; }
        }
        x0[u] = i; x1[u] = e; rdir[u] = dir ? 1 : 0; parent[u] = std::uint32_t(u);
        ++u;
        i = e;
      }
    }
  });

  // Connected components (6-connected) by union-find over the runs: a run joins every run it overlaps in
  // the row below (j-1) and the row behind (k-1). The root of a set is its smallest run index, i.e. the
  // run holding the component's first cell in linear order, so numbering roots in run order gives the
  // same ids as a flood fill started from cells in linear order. O(runs) work instead of O(cells) random
  // accesses; the cost is the two parallel row passes above.
  auto find = [&](std::uint32_t a) {
    while (parent[a] != a) { parent[a] = parent[parent[a]]; a = parent[a]; }
    return a;
  };
  auto unite = [&](std::uint32_t a, std::uint32_t b) {
    a = find(a); b = find(b);
    if (a == b) return;
    if (a < b) parent[b] = a; else parent[a] = b;
  };
  // faces: with weights, the faces between the two rows (x-aligned, nx of them) unless all are open; two
  // overlapping runs are then joined only through a face of positive weight.
  auto joinRows = [&](std::size_t ra, std::size_t rb, const float* faces) {  // runs of two neighbouring rows
    std::size_t a = rowRuns[ra], ae = rowRuns[ra + 1], b = rowRuns[rb], be = rowRuns[rb + 1];
    while (a < ae && b < be) {
      if (x0[a] < x1[b] && x0[b] < x1[a]) {
        bool joined = faces == nullptr;
        for (int i = std::max(x0[a], x0[b]), e = std::min(x1[a], x1[b]); !joined && i < e; ++i) joined = faces[i] > 0.0f;
        if (joined) unite(std::uint32_t(a), std::uint32_t(b));
      }
      if (x1[a] < x1[b]) ++a; else ++b;
    }
  };
  for (std::size_t r = 0; r < rows; ++r) {
    if (rowRuns[r] == rowRuns[r + 1]) continue;
    const std::size_t j = r % std::size_t(ny);
    const float* yFaces = nullptr;
    const float* zFaces = nullptr;
    if (weighted) {
      const std::size_t k = r / std::size_t(ny);
      if (!(ws.rowFacesOpen[r] & 1)) yFaces = fw.y.ptr() + sy * (j + (std::size_t(ny) + 1) * k);
      if (!(ws.rowFacesOpen[r] & 2)) zFaces = fw.z.ptr() + r * sy;
    }
    if (j > 0) joinRows(r - 1, r, yFaces);
    if (r >= std::size_t(ny)) joinRows(r - std::size_t(ny), r, zFaces);
  }
  // Component ids in run order; a component is open if any of its runs touches a Dirichlet value.
  ws.runComponent.resize(total);
  std::int32_t* rcomp = ws.runComponent.data();
  ws.componentOpen.clear();
  for (std::size_t u = 0; u < total; ++u) {
    const std::uint32_t root = find(std::uint32_t(u));
    parent[u] = root;
    if (root == u) { rcomp[u] = std::int32_t(ws.componentOpen.size()); ws.componentOpen.push_back(0); }
    else rcomp[u] = rcomp[root];
    ws.componentOpen[std::size_t(rcomp[u])] |= rdir[u];
  }
  const std::int32_t components = std::int32_t(ws.componentOpen.size());

  // Per-cell component ids (parallel over rows).
  parallelBlocks(rows, grain, [&](std::size_t r0, std::size_t r1) {
    for (std::size_t r = r0; r < r1; ++r)
      for (std::size_t u = rowRuns[r]; u < rowRuns[r + 1]; ++u)
        std::fill(label + r * sy + std::size_t(x0[u]), label + r * sy + std::size_t(x1[u]), rcomp[u]);
  });

  // Runs of enclosed components, grouped per component, each group in linear order (a stable counting
  // sort of the runs by enclosed-component index).
  std::vector<std::int32_t>& compIndex = ws.compIndex;
  compIndex.assign(std::size_t(components), -1);
  int enclosedCount = 0;
  for (std::int32_t c = 0; c < components; ++c)
    if (!ws.componentOpen[std::size_t(c)]) compIndex[std::size_t(c)] = enclosedCount++;
  s.enclosedCellCounts.assign(std::size_t(enclosedCount), 0);
  s.enclosedRuns.clear();
  s.enclosedOffsets.clear();
  if (enclosedCount == 0) return;
  s.enclosedOffsets.assign(std::size_t(enclosedCount) + 1, 0);
  for (std::size_t u = 0; u < total; ++u) {
    const std::int32_t ci = compIndex[std::size_t(rcomp[u])];
    if (ci < 0) continue;
    ++s.enclosedOffsets[std::size_t(ci) + 1];
    s.enclosedCellCounts[std::size_t(ci)] += std::size_t(x1[u] - x0[u]);
  }
  for (int c = 0; c < enclosedCount; ++c) s.enclosedOffsets[std::size_t(c) + 1] += s.enclosedOffsets[std::size_t(c)];
  s.enclosedRuns.resize(s.enclosedOffsets.back());
  std::vector<std::size_t>& cursor = ws.cursor;
  cursor.assign(s.enclosedOffsets.begin(), s.enclosedOffsets.end() - 1);
  for (std::size_t r = 0; r < rows; ++r)
    for (std::size_t u = rowRuns[r]; u < rowRuns[r + 1]; ++u) {
      const std::int32_t ci = compIndex[std::size_t(rcomp[u])];
      if (ci < 0) continue;
      s.enclosedRuns[cursor[std::size_t(ci)]++] = CellRun{r * sy + std::size_t(x0[u]), std::uint32_t(x1[u] - x0[u])};
    }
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
        // The lifted phi of the cell (ghostFluidCellPhi), computed at its first Air face: most Fluid cells
        // have none.
        float pc = 0.0f;
        float count = 0.0f;
        bool air = false;
        auto airWeight = [&](std::size_t n) {
          if (!air) pc = ghostFluidCellPhi(phi, kind, nx, ny, nz, c, thetaMin);
          air = true;
          return ghostFluidWeight(pc, phi[n], thetaMin);
        };
        if (s.weighted) {
          // The face weight times 1/theta on Air faces; closed faces (weight 0) count nothing.
          float w6[6];
          cellFaceWeights(s.weights, nx, ny, r, i, w6);
          auto visitW = [&](bool inside, std::size_t n, bool sideOpen, float wf) {
            if (!(wf > 0.0f)) return;
            if (inside) {
              const std::uint8_t kn = kind[n];
              if (kn == kSolid) return;
              if (kn == kAir) count += wf * airWeight(n);
              else count += wf;
            } else if (sideOpen) {
              count += wf * ghost;
            }
          };
          visitW(i > 0, c - 1, open[0], w6[0]);
          visitW(i < nx - 1, c + 1, open[1], w6[1]);
          visitW(j > 0, c - sy, open[2], w6[2]);
          visitW(j < ny - 1, c + sy, open[3], w6[3]);
          visitW(k > 0, c - sz, open[4], w6[4]);
          visitW(k < nz - 1, c + sz, open[5], w6[5]);
        } else {
          auto visit = [&](bool inside, std::size_t n, bool sideOpen) {
            if (inside) {
              const std::uint8_t kn = kind[n];
              if (kn == kSolid) return;
              if (kn == kAir) count += airWeight(n);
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
        }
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
      poissonApplyRowOf(s, R, r, y);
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
